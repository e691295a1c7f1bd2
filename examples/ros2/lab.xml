<!-- Cyclone DDS on a lab network (docs/ros2.md, "Cyclone DDS configuration"): the robot
     network's interface (here eth1: name yours), multicast discovery as ROS 2 nodes on
     Fast DDS use it by default. Where the switch drops multicast, add every machine as a
     <Peer address="..."/> inside <Discovery><Peers>...</Peers></Discovery> and give the
     ROS 2 side ROS_STATIC_PEERS with this machine's address.
     export CYCLONEDDS_URI=file://$PWD/examples/ros2/lab.xml -->
<CycloneDDS><Domain id="any">
  <General><Interfaces><NetworkInterface name="eth1" multicast="true"/></Interfaces></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>
