<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the relloc_ros nodes (relloc_ros/ros/transport.py applies it).

     The participant's endpoints listen on UDPv4 only: its default unicast locator list is one
     UDPv4 locator with no address and no port, which Fast DDS fills in as it does by default
     (every interface the transport allows, the port of the participant id), without the
     shared-memory locator it would add. A peer on the same host then sends to the node over
     UDP, and a node killed and started again is heard at once: see transport.py for why a
     shared-memory port of a killed process can stay dead for its peers. Discovery
     (SPDP/SEDP) is not changed; the node still sends through shared memory to peers that
     listen on it. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="relloc_ros_node" is_default_profile="true">
      <rtps>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4/>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
