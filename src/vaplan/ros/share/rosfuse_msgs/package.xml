<?xml version="1.0"?>
<package format="2">
  <name>rosfuse_msgs</name>
  <version>1.0.0</version>
  <description>ROSFuse Peripheral and Control messages (vaplan; thesis Fig. 4.12).</description>
  <maintainer email="vaplan@example.org">vaplan</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <build_depend>message_generation</build_depend>
  <depend>std_msgs</depend>
  <exec_depend>message_runtime</exec_depend>
</package>
