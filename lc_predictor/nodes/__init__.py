"""rclpy shells: the fused pipeline node, the three stage nodes, replay and recorder."""
