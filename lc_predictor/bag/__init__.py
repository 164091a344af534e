"""rosbag2 MCAP conversion, replay and recording with rosbags (no rclpy in the conversion code)."""
