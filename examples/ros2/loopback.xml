<!-- Cyclone DDS on one machine: loopback only, no multicast (docs/ros2.md).
     export CYCLONEDDS_URI=file://$PWD/examples/ros2/loopback.xml -->
<CycloneDDS><Domain id="any">
  <General><Interfaces><NetworkInterface name="lo"/></Interfaces>
    <AllowMulticast>false</AllowMulticast></General>
  <Discovery><Peers><Peer address="127.0.0.1"/></Peers>
    <ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>
