"""The Franka Kitchen play world: scripted experts, play generation to rosbag2 with hindsight
annotations, the simulator as a ROS 2 robot, and closed-loop evaluation. CLI: `python -m kitchen`."""
