"""ROS 2 nodes (rclpy): thin translators between topics and the estimator."""
