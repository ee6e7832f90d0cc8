# Written by `python -m kitchen instruction-forms` (kitchen/instruction_forms.py): do not edit by hand.
sequence:
- tasks:
  - microwave
  - kettle
  instruction: crack the microwave open, then get the kettle onto the rear burner
  form: then
- tasks:
  - microwave
  - light switch
  instruction: crack the microwave open before you flick the switch on
  form: order
- tasks:
  - microwave
  - slide cabinet
  instruction: crack the microwave open and then slide the cupboard door aside
  form: then
- tasks:
  - microwave
  - hinge cabinet
  instruction: after you crack the microwave open, swing open the hinged cupboard
  form: order
- tasks:
  - microwave
  - bottom burner
  instruction: first crack the microwave open, then start the bottom burner
  form: then
- tasks:
  - microwave
  - top burner
  instruction: once you crack the microwave open, fire up the top burner
  form: order
- tasks:
  - kettle
  - microwave
  instruction: nudge the kettle toward the back, then crack the microwave open
  form: then
- tasks:
  - kettle
  - light switch
  instruction: flick the switch on after you get the kettle onto the rear burner
  form: order
- tasks:
  - kettle
  - slide cabinet
  instruction: nudge the kettle toward the back and then slide the cupboard door aside
  form: then
- tasks:
  - kettle
  - hinge cabinet
  instruction: get the kettle onto the rear burner and swing open the hinged cupboard
  form: order
- tasks:
  - kettle
  - bottom burner
  instruction: first nudge the kettle toward the back, then start the bottom burner
  form: then
- tasks:
  - kettle
  - top burner
  instruction: get the kettle onto the rear burner before you fire up the top burner
  form: order
- tasks:
  - light switch
  - microwave
  instruction: flick the switch on, then crack the microwave open
  form: then
- tasks:
  - light switch
  - kettle
  instruction: after you light up the kitchen, nudge the kettle toward the back
  form: order
- tasks:
  - light switch
  - slide cabinet
  instruction: flick the switch on and then slide the cupboard door aside
  form: then
- tasks:
  - light switch
  - hinge cabinet
  instruction: once you light up the kitchen, swing open the hinged cupboard
  form: order
- tasks:
  - light switch
  - bottom burner
  instruction: first flick the switch on, then start the bottom burner
  form: then
- tasks:
  - light switch
  - top burner
  instruction: fire up the top burner after you light up the kitchen
  form: order
- tasks:
  - slide cabinet
  - microwave
  instruction: slide that cabinet open, then crack the microwave open
  form: then
- tasks:
  - slide cabinet
  - kettle
  instruction: slide the cupboard door aside and nudge the kettle toward the back
  form: order
- tasks:
  - slide cabinet
  - light switch
  instruction: slide that cabinet open and then light up the kitchen
  form: then
- tasks:
  - slide cabinet
  - hinge cabinet
  instruction: slide the cupboard door aside before you swing open the hinged cupboard
  form: order
- tasks:
  - slide cabinet
  - bottom burner
  instruction: first slide that cabinet open, then start the bottom burner
  form: then
- tasks:
  - slide cabinet
  - top burner
  instruction: after you slide the cupboard door aside, fire up the top burner
  form: order
- tasks:
  - hinge cabinet
  - microwave
  instruction: swing open the hinged cupboard, then crack the microwave open
  form: then
- tasks:
  - hinge cabinet
  - kettle
  instruction: once you open the cupboard with the hinges, nudge the kettle toward the back
  form: order
- tasks:
  - hinge cabinet
  - light switch
  instruction: swing open the hinged cupboard and then light up the kitchen
  form: then
- tasks:
  - hinge cabinet
  - slide cabinet
  instruction: slide that cabinet open after you open the cupboard with the hinges
  form: order
- tasks:
  - hinge cabinet
  - bottom burner
  instruction: first swing open the hinged cupboard, then start the bottom burner
  form: then
- tasks:
  - hinge cabinet
  - top burner
  instruction: open the cupboard with the hinges and fire up the top burner
  form: order
- tasks:
  - bottom burner
  - microwave
  instruction: fire up the bottom burner, then crack the microwave open
  form: then
- tasks:
  - bottom burner
  - kettle
  instruction: start the bottom burner before you nudge the kettle toward the back
  form: order
- tasks:
  - bottom burner
  - light switch
  instruction: fire up the bottom burner and then light up the kitchen
  form: then
- tasks:
  - bottom burner
  - slide cabinet
  instruction: after you start the bottom burner, slide that cabinet open
  form: order
- tasks:
  - bottom burner
  - hinge cabinet
  instruction: first fire up the bottom burner, then open the cupboard with the hinges
  form: then
- tasks:
  - bottom burner
  - top burner
  instruction: once you start the bottom burner, fire up the top burner
  form: order
- tasks:
  - top burner
  - microwave
  instruction: fire up the top burner, then crack the microwave open
  form: then
- tasks:
  - top burner
  - kettle
  instruction: nudge the kettle toward the back after you start the top burner
  form: order
- tasks:
  - top burner
  - light switch
  instruction: fire up the top burner and then light up the kitchen
  form: then
- tasks:
  - top burner
  - slide cabinet
  instruction: start the top burner and slide that cabinet open
  form: order
- tasks:
  - top burner
  - hinge cabinet
  instruction: first fire up the top burner, then open the cupboard with the hinges
  form: then
- tasks:
  - top burner
  - bottom burner
  instruction: start the top burner before you fire up the bottom burner
  form: order
chain:
- tasks:
  - light switch
  - hinge cabinet
  - slide cabinet
  - top burner
  - bottom burner
  instruction: flick the switch on, then open the cupboard with the hinges, then slide that cabinet open, then start the top burner, then fire up the bottom burner
- tasks:
  - bottom burner
  - light switch
  - hinge cabinet
  - top burner
  - kettle
  instruction: first start the bottom burner, second flick the switch on, third open the cupboard with the hinges, fourth fire up the top burner, finally get the kettle onto the rear burner
- tasks:
  - light switch
  - kettle
  - slide cabinet
  - top burner
  - microwave
  instruction: 1. flick the switch on 2. get the kettle onto the rear burner 3. slide that cabinet open 4. start the top burner 5. crack the microwave open
- tasks:
  - hinge cabinet
  - microwave
  - top burner
  - light switch
  - bottom burner
  instruction: open the cupboard with the hinges, crack the microwave open, start the top burner, flick the switch on and start the bottom burner
- tasks:
  - light switch
  - slide cabinet
  - hinge cabinet
  - top burner
  - bottom burner
  instruction: flick the switch on, then slide the cupboard door aside, then swing open the hinged cupboard, then start the top burner, then fire up the bottom burner
- tasks:
  - hinge cabinet
  - slide cabinet
  - light switch
  - kettle
  - bottom burner
  instruction: first open the cupboard with the hinges, second slide that cabinet open, third light up the kitchen, fourth nudge the kettle toward the back, finally start the bottom burner
- tasks:
  - top burner
  - hinge cabinet
  - kettle
  - light switch
  - slide cabinet
  instruction: 1. fire up the top burner 2. open the cupboard with the hinges 3. nudge the kettle toward the back 4. light up the kitchen 5. slide that cabinet open
- tasks:
  - kettle
  - microwave
  - hinge cabinet
  - light switch
  - slide cabinet
  instruction: get the kettle onto the rear burner, crack the microwave open, open the cupboard with the hinges, flick the switch on and slide the cupboard door aside
- tasks:
  - top burner
  - slide cabinet
  - kettle
  - bottom burner
  - light switch
  instruction: fire up the top burner, then slide the cupboard door aside, then nudge the kettle toward the back, then start the bottom burner, then flick the switch on
- tasks:
  - light switch
  - top burner
  - hinge cabinet
  - bottom burner
  - microwave
  instruction: first light up the kitchen, second fire up the top burner, third open the cupboard with the hinges, fourth fire up the bottom burner, finally crack the microwave open
- tasks:
  - hinge cabinet
  - kettle
  - top burner
  - microwave
  - bottom burner
  instruction: 1. swing open the hinged cupboard 2. get the kettle onto the rear burner 3. fire up the top burner 4. crack the microwave open 5. fire up the bottom burner
- tasks:
  - light switch
  - microwave
  - kettle
  - top burner
  - hinge cabinet
  instruction: light up the kitchen, crack the microwave open, get the kettle onto the rear burner, fire up the top burner and open the cupboard with the hinges
- tasks:
  - slide cabinet
  - kettle
  - microwave
  - bottom burner
  - light switch
  instruction: slide that cabinet open, then get the kettle onto the rear burner, then crack the microwave open, then start the bottom burner, then flick the switch on
- tasks:
  - light switch
  - slide cabinet
  - bottom burner
  - microwave
  - top burner
  instruction: first light up the kitchen, second slide that cabinet open, third start the bottom burner, fourth crack the microwave open, finally start the top burner
- tasks:
  - kettle
  - microwave
  - slide cabinet
  - bottom burner
  - top burner
  instruction: 1. nudge the kettle toward the back 2. crack the microwave open 3. slide that cabinet open 4. start the bottom burner 5. fire up the top burner
- tasks:
  - hinge cabinet
  - light switch
  - bottom burner
  - microwave
  - kettle
  instruction: open the cupboard with the hinges, flick the switch on, start the bottom burner, crack the microwave open and get the kettle onto the rear burner
- tasks:
  - top burner
  - bottom burner
  - hinge cabinet
  - microwave
  - kettle
  instruction: fire up the top burner, then start the bottom burner, then swing open the hinged cupboard, then crack the microwave open, then nudge the kettle toward the back
- tasks:
  - bottom burner
  - microwave
  - kettle
  - hinge cabinet
  - top burner
  instruction: first start the bottom burner, second crack the microwave open, third get the kettle onto the rear burner, fourth swing open the hinged cupboard, finally start the top burner
- tasks:
  - kettle
  - slide cabinet
  - microwave
  - bottom burner
  - hinge cabinet
  instruction: 1. nudge the kettle toward the back 2. slide the cupboard door aside 3. crack the microwave open 4. start the bottom burner 5. swing open the hinged cupboard
- tasks:
  - light switch
  - top burner
  - kettle
  - bottom burner
  - slide cabinet
  instruction: light up the kitchen, fire up the top burner, get the kettle onto the rear burner, fire up the bottom burner and slide the cupboard door aside
refuse:
- task: none
  instruction: close the microwave
- task: none
  instruction: don't open the microwave
- task: none
  instruction: pull the kettle towards you
- task: none
  instruction: do not move the kettle
- task: none
  instruction: turn off the light
- task: none
  instruction: never touch the light switch
- task: none
  instruction: close the sliding cabinet
- task: none
  instruction: don't open the sliding cabinet
- task: none
  instruction: shut the hinged cabinet door
- task: none
  instruction: do not open the hinge cabinet
- task: none
  instruction: turn the bottom burner off
- task: none
  instruction: don't light the bottom burner
- task: none
  instruction: switch off the top burner
- task: none
  instruction: never turn on the top burner
