"""ROS glue shared by every kr6 node: names on the wire, QoS profiles, conversions."""
