"""Pure core of the method: numpy/scipy only, no rclpy."""
