"""MCAP run logs in the rosbag2 (Jazzy) layout: writer, reader, QoS YAML, message definitions."""
