"""IQ Relay Lab relays: elements (iq_relay.core, no ROS) and their ROS 2 nodes."""
