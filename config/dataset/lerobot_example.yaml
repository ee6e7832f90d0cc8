# playfusion dataset import --lerobot DATASET_DIR --config config/dataset/lerobot_example.yaml --out CACHE
# How a LeRobotDataset's features become the model's inputs (docs/lerobot.md). Every key is optional:
# without this file, `observation.state` and `action` are taken whole (every entry but the last is an
# arm joint, the last the gripper width) and every camera feature at its own size.
state_feature: observation.state          # a float vector feature of info.json
action_feature: action                    # the commanded targets, the same entries as the state
arm_joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
gripper_joint_names: [gripper_width]      # entries summed into the gripper width (two fingers: name both)
cameras:                                  # model camera name -> feature and the model's image size
  front: {feature: observation.images.front, height: 96, width: 96}   # video (MP4) or image (PNG/JPEG) feature
dt_s: 0.1                                 # the policy period: 1/fps or a whole multiple of it (every n-th frame)
unlabelled_tasks: []                      # tasks that mean "no instruction" (say, [play]): no segment for their frames
