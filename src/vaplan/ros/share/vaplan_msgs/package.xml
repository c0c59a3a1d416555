<?xml version="1.0"?>
<package format="2">
  <name>vaplan_msgs</name>
  <version>1.0.0</version>
  <description>vaplan executive messages: module action, state, events.</description>
  <maintainer email="vaplan@example.org">vaplan</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <build_depend>message_generation</build_depend>
  <depend>std_msgs</depend>
  <depend>actionlib_msgs</depend>
  <exec_depend>message_runtime</exec_depend>
</package>
