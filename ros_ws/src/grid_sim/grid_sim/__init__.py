"""IQ Relay Lab simulator: the test system, the EMT core (grid_sim.emt, no ROS) and its node."""
