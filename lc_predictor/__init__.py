"""Lane-change intention prediction for surrounding vehicles on highways (ROS 2 Jazzy)."""
