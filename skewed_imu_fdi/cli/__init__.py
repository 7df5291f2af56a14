"""The user's command-line tools that need no ROS graph: simulate, replay, plot (and their
shared parameter loading and one-line errors in `common`)."""
