<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the joint graph's nodes (joint_msgs_py.interface.
  FASTDDS_PROFILES; every node sets FASTDDS_DEFAULT_PROFILES_FILE to it unless the
  environment names another).

  The shared-memory transport's defaults (a 0.5 MB segment, 512 descriptors per port) overflow
  at 1 kHz: about 25 topics reach the recorder's port per period, and a reader process that
  the 2-core machine deschedules for a few tens of ms loses samples at the transport.
  Reliable QoS repairs them, but only after a heartbeat, so the FDI saw them as late and
  missing (measured: 4,163 of 5,000 samples of a 5 s run with a slow reader).  A deeper port
  and a larger segment absorb such stalls.  UDPv4 stays for discovery and other hosts.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>joint_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
        <port_queue_capacity>4096</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>joint_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="joint_graph" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>joint_shm</transport_id>
          <transport_id>joint_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
