"""What the plant (grid_sim) and the IED (iq_relay) share, so that neither depends on the other.

The sampled-value stream's codec (sv_cdr), the time base (timebase), the
topics and their QoS (topics), the process runtime and its executor
(runtime), the readiness gate (discovery), lockstep pacing (pacing), the
supervisor of node processes (supervisor), ROS domain claims (domains), run
identity (runs) and the hot-path logger (fastlog); iec61850 is the IEC 61850 process bus on the wire
(Sampled Values, GOOSE, pcapng captures, raw Ethernet links), without ROS.
"""
