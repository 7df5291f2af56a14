"""Command-line tools: simulate, replay, demo, bench (no ROS graph needed)."""
