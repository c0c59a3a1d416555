"""vaplan on a robot: ROS 1 (rospy, a real ``rosmaster``) and ROS 2 on the DDS wire (Cyclone DDS).

* :mod:`~vaplan.ros.msgs` - the ``rosfuse_msgs`` / ``vaplan_msgs`` packages, generated with genpy;
* :mod:`~vaplan.ros.ros1` - the ROS 1 bus of the ROSFuse bridge (``/rosfuse/...`` topics);
* :mod:`~vaplan.ros.ros2` - ROS 2 topics over raw DDS without rclpy (``rt/rosfuse/...``);
* :mod:`~vaplan.ros.executive_node` - the executive as a ROS 1 node, modules as actionlib actions;
* ``examples/ros_module_server.py`` - a worked example of a module action server.

Nothing here is imported by ``import vaplan``; the ROS 1 modules come from the Debian packages
(:mod:`~vaplan.ros._debian`). How to run it all: ``docs/ros.md``.
"""
