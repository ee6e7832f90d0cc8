bags:
- kitchen_0000
- kitchen_0001
- kitchen_0002
- kitchen_0003
- kitchen_0004
- kitchen_0005
- kitchen_0006
- kitchen_0007
annotations: annotations.yaml
cameras:
  front:
    topic: /camera/image_raw
    height: 32
    width: 32
joint_states_topic: /joint_states
command_topic: /playfusion/joint_command
gripper_command_topic: /playfusion/gripper_command
arm_joint_names:
- panda_joint1
- panda_joint2
- panda_joint3
- panda_joint4
- panda_joint5
- panda_joint6
- panda_joint7
gripper_joint_names:
- panda_finger_joint1
- panda_finger_joint2
dt_s: 0.1
