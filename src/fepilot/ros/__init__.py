"""Deployment on a real Duckiebot: the ROS 1 node (rospy is an optional dependency).

- :mod:`fepilot.ros.config`: the node's configuration (its safety rules go to the one drive loop,
  :mod:`fepilot.drive.loop`);
- :mod:`fepilot.ros.messages`: duckietown_msgs classes generated from the shipped .msg files;
- :mod:`fepilot.ros.node`: the rospy glue (``fepilot ros``);
- :mod:`fepilot.ros.rosenv`: finding rospy outside the virtual environment.

Importing this package does not import rospy.
"""
