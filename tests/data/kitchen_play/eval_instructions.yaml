single:
- task: microwave
  instruction: could you open the microwave for me
- task: microwave
  instruction: crack the microwave open
- task: microwave
  instruction: I need the microwave door opened
- task: kettle
  instruction: nudge the kettle toward the back
- task: kettle
  instruction: the kettle should go to the far burner
- task: kettle
  instruction: get the kettle onto the rear burner
- task: light switch
  instruction: please turn the lights on
- task: light switch
  instruction: light up the kitchen
- task: light switch
  instruction: flick the switch on
- task: slide cabinet
  instruction: slide that cabinet open
- task: slide cabinet
  instruction: could you open the sliding cupboard
- task: slide cabinet
  instruction: slide the cupboard door aside
- task: hinge cabinet
  instruction: open the cupboard with the hinges
- task: hinge cabinet
  instruction: swing open the hinged cupboard
- task: hinge cabinet
  instruction: please open the hinged door
- task: bottom burner
  instruction: fire up the bottom burner
- task: bottom burner
  instruction: turn the knob for the lower burner
- task: bottom burner
  instruction: start the bottom burner
- task: top burner
  instruction: fire up the top burner
- task: top burner
  instruction: turn the knob for the upper burner
- task: top burner
  instruction: start the top burner
sequence:
- tasks:
  - microwave
  - kettle
  instruction: first I need the microwave door opened, then the kettle should go to
    the far burner
- tasks:
  - microwave
  - light switch
  instruction: could you open the microwave for me and then please turn the lights
    on
- tasks:
  - microwave
  - slide cabinet
  instruction: could you open the microwave for me and then slide that cabinet open
- tasks:
  - microwave
  - hinge cabinet
  instruction: I need the microwave door opened and after that swing open the hinged
    cupboard
- tasks:
  - microwave
  - bottom burner
  instruction: crack the microwave open and after that turn the knob for the lower
    burner
- tasks:
  - microwave
  - top burner
  instruction: first I need the microwave door opened, then turn the knob for the
    upper burner
- tasks:
  - kettle
  - microwave
  instruction: the kettle should go to the far burner, then I need the microwave door
    opened
- tasks:
  - kettle
  - light switch
  instruction: get the kettle onto the rear burner and then flick the switch on
- tasks:
  - kettle
  - slide cabinet
  instruction: first the kettle should go to the far burner, then slide the cupboard
    door aside
- tasks:
  - kettle
  - hinge cabinet
  instruction: first nudge the kettle toward the back, then please open the hinged
    door
- tasks:
  - kettle
  - bottom burner
  instruction: get the kettle onto the rear burner and then fire up the bottom burner
- tasks:
  - kettle
  - top burner
  instruction: first get the kettle onto the rear burner, then fire up the top burner
- tasks:
  - light switch
  - microwave
  instruction: please turn the lights on, then could you open the microwave for me
- tasks:
  - light switch
  - kettle
  instruction: light up the kitchen and then the kettle should go to the far burner
- tasks:
  - light switch
  - slide cabinet
  instruction: please turn the lights on and then slide that cabinet open
- tasks:
  - light switch
  - hinge cabinet
  instruction: first flick the switch on, then swing open the hinged cupboard
- tasks:
  - light switch
  - bottom burner
  instruction: please turn the lights on and after that turn the knob for the lower
    burner
- tasks:
  - light switch
  - top burner
  instruction: light up the kitchen and after that turn the knob for the upper burner
- tasks:
  - slide cabinet
  - microwave
  instruction: slide the cupboard door aside, then I need the microwave door opened
- tasks:
  - slide cabinet
  - kettle
  instruction: first slide the cupboard door aside, then get the kettle onto the rear
    burner
- tasks:
  - slide cabinet
  - light switch
  instruction: first slide the cupboard door aside, then flick the switch on
- tasks:
  - slide cabinet
  - hinge cabinet
  instruction: could you open the sliding cupboard and then please open the hinged
    door
- tasks:
  - slide cabinet
  - bottom burner
  instruction: could you open the sliding cupboard and after that start the bottom
    burner
- tasks:
  - slide cabinet
  - top burner
  instruction: could you open the sliding cupboard, then turn the knob for the upper
    burner
- tasks:
  - hinge cabinet
  - microwave
  instruction: first swing open the hinged cupboard, then crack the microwave open
- tasks:
  - hinge cabinet
  - kettle
  instruction: please open the hinged door and after that nudge the kettle toward
    the back
- tasks:
  - hinge cabinet
  - light switch
  instruction: first swing open the hinged cupboard, then light up the kitchen
- tasks:
  - hinge cabinet
  - slide cabinet
  instruction: swing open the hinged cupboard, then slide that cabinet open
- tasks:
  - hinge cabinet
  - bottom burner
  instruction: first please open the hinged door, then turn the knob for the lower
    burner
- tasks:
  - hinge cabinet
  - top burner
  instruction: swing open the hinged cupboard, then start the top burner
- tasks:
  - bottom burner
  - microwave
  instruction: fire up the bottom burner, then I need the microwave door opened
- tasks:
  - bottom burner
  - kettle
  instruction: first fire up the bottom burner, then get the kettle onto the rear
    burner
- tasks:
  - bottom burner
  - light switch
  instruction: fire up the bottom burner, then please turn the lights on
- tasks:
  - bottom burner
  - slide cabinet
  instruction: start the bottom burner and after that could you open the sliding cupboard
- tasks:
  - bottom burner
  - hinge cabinet
  instruction: fire up the bottom burner and after that open the cupboard with the
    hinges
- tasks:
  - bottom burner
  - top burner
  instruction: start the bottom burner and then fire up the top burner
- tasks:
  - top burner
  - microwave
  instruction: first start the top burner, then crack the microwave open
- tasks:
  - top burner
  - kettle
  instruction: fire up the top burner, then get the kettle onto the rear burner
- tasks:
  - top burner
  - light switch
  instruction: first start the top burner, then flick the switch on
- tasks:
  - top burner
  - slide cabinet
  instruction: fire up the top burner and then slide the cupboard door aside
- tasks:
  - top burner
  - hinge cabinet
  instruction: turn the knob for the upper burner and after that swing open the hinged
    cupboard
- tasks:
  - top burner
  - bottom burner
  instruction: fire up the top burner and then start the bottom burner
