<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile of the SQPD cell: transports sized for point clouds.

  A /points2 cloud is large (the simulated NFOV 2x2-binned 320 x 288 cloud is 1.5 MB; the Kinect's
  NFOV unbinned 640 x 576 with rgb is 11.8 MB) and its subscribers read it best effort
  (sensor-data QoS). With Fast DDS's built-in transports such a message is often lost whole:
  over shared memory because the writer's default 512 KiB segment cannot hold it while a busy
  reader still holds earlier fragments, over UDP because the burst of fragments overflows the
  default socket buffer. Measured on one host, five 288 x 320 clouds one second apart to a busy
  cloud_preprocessor: 1-3 of 5 arrived with the built-in transports, 5 of 5 with this profile.

  env.sh and the launch files point FASTRTPS_DEFAULT_PROFILES_FILE (Fast DDS 2.x, ROS 2 Jazzy)
  here unless it is set already. The UDP buffer sizes are requests: the kernel caps them at
  net.core.rmem_max / wmem_max (raise those on a host that receives clouds from another one).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sqpd_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>  <!-- 32 MiB: a few full Kinect clouds -->
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sqpd_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>  <!-- 4 MiB -->
        <receiveBufferSize>4194304</receiveBufferSize>  <!-- 4 MiB -->
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sqpd_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sqpd_shm</transport_id>
          <transport_id>sqpd_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
