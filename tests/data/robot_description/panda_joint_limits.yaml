# ros2_control joint limits of the Franka Panda (acceleration and jerk as libfranka states them; the
# reference limits table). A test fixture for joint_limits_file (src/control/robot_description.rs).
joint_limits:
  panda_joint1: {has_position_limits: true, min_position: -2.8973, max_position: 2.8973, has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
  panda_joint2: {has_position_limits: true, min_position: -1.7628, max_position: 1.7628, has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 7.5, has_jerk_limits: true, max_jerk: 3750.0}
  panda_joint3: {has_position_limits: true, min_position: -2.8973, max_position: 2.8973, has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
  panda_joint4: {has_position_limits: true, min_position: -3.0718, max_position: -0.0698, has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 12.5, has_jerk_limits: true, max_jerk: 6250.0}
  panda_joint5: {has_position_limits: true, min_position: -2.8973, max_position: 2.8973, has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
  panda_joint6: {has_position_limits: true, min_position: -0.0175, max_position: 3.7525, has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
  panda_joint7: {has_position_limits: true, min_position: -2.8973, max_position: 2.8973, has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
