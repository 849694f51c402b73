"""The bag stack: ROS 2 MCAP writer, message definitions, recorder, player and tools."""
