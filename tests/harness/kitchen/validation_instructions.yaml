# A second set of unseen kitchen instructions, written after the held-out set's results were known
# (kitchen/language.py HELD_OUT is the evaluation set of generate's eval_instructions.yaml). Choices
# made by looking at held-out failures, such as `instruction_grounding`, are checked on these too.
# None of them is a training phrase (tests/harness/test_kitchen.py). Single tasks only.
single:
- task: microwave
  instruction: pop the microwave open
- task: microwave
  instruction: can you get the microwave door open
- task: microwave
  instruction: open the door of the microwave please
- task: microwave
  instruction: I want the microwave opened
- task: kettle
  instruction: push the kettle to the back burner please
- task: kettle
  instruction: move the kettle away from the front
- task: kettle
  instruction: shove the kettle backwards
- task: kettle
  instruction: can you slide the kettle back
- task: light switch
  instruction: switch the light on please
- task: light switch
  instruction: can you turn on the lamp
- task: light switch
  instruction: hit the light switch
- task: light switch
  instruction: lights on
- task: slide cabinet
  instruction: open the sliding door
- task: slide cabinet
  instruction: slide the cabinet to the side
- task: slide cabinet
  instruction: push the cabinet door sideways
- task: slide cabinet
  instruction: can you slide open the cabinet
- task: hinge cabinet
  instruction: open the left cupboard door
- task: hinge cabinet
  instruction: swing the hinged door open
- task: hinge cabinet
  instruction: pull the cabinet door on the left open
- task: hinge cabinet
  instruction: open the door that swings
- task: bottom burner
  instruction: turn the lower knob
- task: bottom burner
  instruction: ignite the bottom burner
- task: bottom burner
  instruction: switch the front burner on
- task: bottom burner
  instruction: can you light the lower burner
- task: top burner
  instruction: turn the upper knob
- task: top burner
  instruction: ignite the top burner
- task: top burner
  instruction: switch the back burner on
- task: top burner
  instruction: can you light the upper burner
