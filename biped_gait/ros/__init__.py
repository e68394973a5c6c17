"""ROS 2 adapters (rclpy) over the numpy core."""
