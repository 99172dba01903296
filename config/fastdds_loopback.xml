<?xml version="1.0" encoding="UTF-8"?>
<!--
  Keeps every DDS participant of this project on this machine.
  Only two transports exist: shared memory and UDPv4 whitelisted to 127.0.0.1;
  the builtin transports (which would open UDP on every interface) are off, and
  discovery is unicast to 127.0.0.1 (no multicast locator is ever opened).
  Applied by puma_uncertainty.ros.dds with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  (LOCALHOST would make rmw add its own transports again).
  For several hosts, set PUMA_UNCERTAINTY_DDS=system (see README).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>puma_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>puma_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- Participant ids probed on each initial peer: more than the processes of a suite. -->
        <maxInitialPeersRange>64</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="puma_loopback_participant" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>puma_shm</transport_id>
          <transport_id>puma_loopback_udp</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>

    <!-- Reliable writers send their periodic heartbeat every 50 ms instead of 3 s: a reader
         acknowledges (wait_for_all_acked) and a lost sample is repaired within tens of ms.
         The period only runs while samples are unacknowledged; on loopback it costs nothing. -->
    <data_writer profile_name="puma_loopback_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
