"""The IEC 61850 process bus on the wire, without ROS: Sampled Values (9-2), GOOSE (8-1), pcapng, raw links.

- `sv`: IEC 61850-9-2 Sampled Values, the 9-2LE and IEC 61869-9 profiles: configuration, a
  template encoder fast enough for 4000 frames/s from Python, and a strict decoder for any merging
  unit's frames.
- `goose`: IEC 61850-8-1 GOOSE: configuration, encoder and decoder of the PDU with its MMS Data
  values, and the retransmission schedule (no clock of its own).
- `pcap`: a pcapng writer (nanosecond timestamps, one interface block per interface name) and a
  reader of pcapng and classic pcap.
- `link`: an AF_PACKET raw socket on one interface, filtered by EtherType, with kernel receive
  timestamps.

Plain Python and numpy: importable on the plant side and on the relay side alike (no ROS, no plant
or relay import). Codecs are the lab's own (each module says why); tshark decodes independently in
the tests.
"""
