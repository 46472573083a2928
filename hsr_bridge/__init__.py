"""activetrack's robot side: the built-in HSR simulator, the ROS 2 bridge and the fake HSR node."""
