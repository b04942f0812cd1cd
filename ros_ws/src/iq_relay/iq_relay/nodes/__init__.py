"""ROS 2 nodes of IQ Relay Lab: thin adapters around the ROS-free cores."""
