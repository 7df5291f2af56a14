"""The ROS 2 layer, the only one that imports rclpy: simulator_node, fdi_node and record, with
their parameter declarations (`params`), shared plumbing (`common`) and fdi_node's latency
account (`latency`). `specs` alone is pure Python, so the command-line tools can read the
nodes' parameter names."""
