<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS defaults for the surface_following graph (applied by every node and tool of the
  package unless FASTRTPS_DEFAULT_PROFILES_FILE is already set).

  A reliable reader acknowledges what it received when the writer's heartbeat asks. Fast DDS
  sends one every 3 s by default, so a node that finishes its run (arm_sim) and waits for
  its last messages to be acknowledged would wait up to 3 s; at 0.1 s it waits about 0.1 s.
  Every other QoS comes from the code (rmw applies the ROS QoS over these defaults).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="surface_following_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
