# playfusion dataset import config (docs/play-data.md "Play data"). Paths are relative to this file.
bags: [../../recordings/play_0, ../../recordings/play_1]   # rosbag2 folders, .mcap or .db3 files
annotations: ../../recordings/annotations.yaml           # segments {bag, start, end, instruction}, seconds from bag start
cameras:                                                 # model camera name -> topic and the model's image size
  front: {topic: /camera/image_raw, height: 96, width: 96}   # sensor_msgs/Image or CompressedImage (JPEG/PNG)
joint_states_topic: /joint_states
command_topic: /playfusion/joint_command                 # std_msgs/Float64MultiArray of arm joint targets
gripper_command_topic: /playfusion/gripper_command       # std_msgs/Float64; null: the measured width
arm_joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
gripper_joint_names: [fr3_finger_joint1, fr3_finger_joint2]
dt_s: 0.1                                                # the policy period the streams are resampled to
