<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the joint graph's nodes (joint_msgs_py.interface.FASTDDS_PROFILES).
  Every node names it in FASTRTPS_DEFAULT_PROFILES_FILE (the variable Jazzy's Fast DDS 2.x
  reads) and FASTDDS_DEFAULT_PROFILES_FILE (Fast DDS 3.x) unless the environment names a file.

  - Shared memory: the defaults (a 0.5 MB segment, 512 descriptors per port) are small for
    1 kHz, where about 25 messages per period reach the recorder's port and a reader process
    the 2-core machine deschedules for tens of ms must not lose samples at the transport
    (reliable QoS repairs them only after a heartbeat).  UDPv4 stays for discovery and other
    hosts.
  - Writers: a heartbeat every 100 ms instead of every 3 s.  A reliable writer learns that its
    readers have every sample only from their answer to a heartbeat: with 3 s, the plant's
    end of run waited about 2 s for acknowledgements (measured: a 5 s lock-step run with one
    remote reader, 2.1 s of its 3.3 s), and a lost sample waited as long for its repair.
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
    <data_writer profile_name="joint_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
