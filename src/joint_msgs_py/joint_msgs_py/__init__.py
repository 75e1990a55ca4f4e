"""Joint interfaces: topic names, QoS profiles, message <-> array conversions, MCAP bag I/O."""
