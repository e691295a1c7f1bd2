"""vfkit on ROS 2, without rclpy: ROS 2's standard messages, names and QoS spoken directly
over DDS with Cyclone DDS (``pip install 'vfkit[ros2]'``); see docs/ros2.md.

``names`` (topic and type names on the wire), ``msgs`` (the message types), ``qos`` (the
profiles), ``endpoint`` (a participant with ROS 2 publishers and subscriptions).
"""
