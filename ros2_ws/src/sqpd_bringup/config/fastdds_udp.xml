<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile of the SQPD cell without the shared-memory transport: UDPv4 only,
  with fastdds.xml's socket buffers (tests/ros/test_launch_files.py keeps the two in step).

  For a graph whose nodes may die and be restarted while the others run (a crash, an out-of-memory
  kill; tests/ros/test_faults.py). Over shared memory, Fast DDS 2.14 (the pip wheels' and Jazzy's)
  removes the port segment of a dead process when a restarted one takes the same port, while live
  participants still write into the removed segment: what they send to the restarted node is lost
  (upstream eProsima/Fast-DDS issue 5053, pull request 4728). Seen in this repository's fault tests
  with fastdds.xml: a live mpc_planner got no /clock from a restarted sim_bridge in 120 s.
  Over UDP a restarted participant is discovered like a new one. The cost: every message is
  copied through the loopback interface instead of shared memory.

  Use it by pointing FASTRTPS_DEFAULT_PROFILES_FILE here in every shell of the graph (env.sh
  keeps a value that is set already), with ROS_AUTOMATIC_DISCOVERY_RANGE unset or SUBNET: under
  LOCALHOST, ROS 2 Jazzy's rmw_fastrtps adds its own shared-memory and UDP transports to the
  profile's (the transports of this file, and fastdds.xml's sizes, then no longer hold alone).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sqpd_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>  <!-- 4 MiB -->
        <receiveBufferSize>4194304</receiveBufferSize>  <!-- 4 MiB -->
        <!-- participants per host reached by the localhost initial peer (ROS's LOCALHOST has 32) -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sqpd_participant_udp" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sqpd_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>  <!-- this host by unicast, other hosts by the default multicast -->
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
            <locator><udpv4><address>239.255.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
