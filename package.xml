<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>playfusion</name>
  <version>0.1.0</version>
  <description>PlayFusion policy node: language-conditioned diffusion over joint-space action chunks, served over ROS 2 (`ros2 run playfusion playfusion serve ...`).</description>
  <maintainer email="maintainers@playfusion.dev">playfusion maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The node is pure Rust (ros2-client/RustDDS): it builds with cargo, through colcon-ros-cargo
       (`cargo ament-build`), and needs no ROS library at build time. The messages it publishes are
       playfusion_msgs (msg/), built beside it for other nodes to read. -->
  <exec_depend>playfusion_msgs</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
