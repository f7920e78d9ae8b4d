"""Deployment on a real Duckiebot: the ROS 1 node (rospy is an optional dependency)."""
