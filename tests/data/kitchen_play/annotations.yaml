segments:
- bag: kitchen_0000
  start: 0.6
  end: 7.38
  instruction: relocate the kettle to the rear burner
- bag: kitchen_0000
  start: 10.42
  end: 17.62
  instruction: pull the microwave open
- bag: kitchen_0000
  start: 0.6
  end: 17.62
  instruction: first shift the kettle backwards, then open up the microwave
- bag: kitchen_0001
  start: 0.34
  end: 5.36
  instruction: slide the kettle away from you
- bag: kitchen_0001
  start: 9.6
  end: 14.48
  instruction: turn on the front burner
- bag: kitchen_0001
  start: 0.34
  end: 14.48
  instruction: shift the kettle backwards, then rotate the bottom burner knob
- bag: kitchen_0002
  start: 1.28
  end: 6.34
  instruction: rotate the top burner knob
- bag: kitchen_0002
  start: 7.78
  end: 14.6
  instruction: pull the microwave open
- bag: kitchen_0002
  start: 20.18
  end: 25.86
  instruction: relocate the kettle to the rear burner
- bag: kitchen_0002
  start: 32.44
  end: 38.62
  instruction: open the sliding cabinet
- bag: kitchen_0002
  start: 1.28
  end: 14.6
  instruction: turn the top knob of the stove, then pull the microwave open
- bag: kitchen_0002
  start: 7.78
  end: 25.86
  instruction: pull open the door of the microwave, then slide the kettle away from
    you
- bag: kitchen_0002
  start: 20.18
  end: 38.62
  instruction: slide the kettle to the back burner, then slide the cabinet door to
    the right
- bag: kitchen_0003
  start: 0.78
  end: 7.28
  instruction: push the sliding door to the right
- bag: kitchen_0003
  start: 10.96
  end: 15.04
  instruction: push the light switch to the left
- bag: kitchen_0003
  start: 16.72
  end: 21.74
  instruction: turn the upper stove knob
- bag: kitchen_0003
  start: 0.78
  end: 15.04
  instruction: open the sliding door of the cabinet and after that flip the light
    switch
- bag: kitchen_0003
  start: 10.96
  end: 21.74
  instruction: turn the light switch on, then turn on the top burner
- bag: kitchen_0004
  start: 0.46
  end: 10.42
  instruction: swing the cabinet door open
- bag: kitchen_0004
  start: 24.32
  end: 30.08
  instruction: twist the top knob
- bag: kitchen_0004
  start: 0.46
  end: 30.08
  instruction: open the hinged cabinet door and then twist the upper knob
- bag: kitchen_0005
  start: 0.38
  end: 6.06
  instruction: rotate the bottom burner knob
- bag: kitchen_0005
  start: 7.7
  end: 15.7
  instruction: open the microwave door
- bag: kitchen_0005
  start: 0.38
  end: 15.7
  instruction: first rotate the bottom burner knob, then pull the microwave door towards
    you
- bag: kitchen_0006
  start: 0.54
  end: 6.66
  instruction: make the microwave open
- bag: kitchen_0006
  start: 26.88
  end: 31.82
  instruction: push the kettle to the back of the stove
- bag: kitchen_0006
  start: 0.54
  end: 31.82
  instruction: pull open the door of the microwave and after that relocate the kettle
    to the rear burner
- bag: kitchen_0007
  start: 2.06
  end: 10.36
  instruction: pull the microwave open
