"""Deployment on a real Duckiebot: the ROS 1 node (rospy is an optional dependency).

- :mod:`fepilot.ros.loop`: the control loop and its safety rules, without ROS;
- :mod:`fepilot.ros.messages`: duckietown_msgs classes generated from the shipped .msg files;
- :mod:`fepilot.ros.node`: the rospy glue (``fepilot ros``);
- :mod:`fepilot.ros.rosenv`: finding rospy outside the virtual environment.

Importing this package does not import rospy.
"""
