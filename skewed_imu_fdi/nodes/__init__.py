"""The ROS 2 nodes (simulator_node, fdi_node) and the record tool; they import rclpy.

`specs` alone is pure Python, so the command-line tools can read the nodes' parameter names.
"""
