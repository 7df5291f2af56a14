"""Input and output without ROS: rosbag2 bags through rosbags and mcap (`bags`), bags that
survive their recorder (`durable_bag`), ROS 2 parameter files (`params`), JSON (`jsonio`)."""
