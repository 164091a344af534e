"""rclpy shells: tracker adapter, estimator, predictor and the single-process pipeline."""
