"""MCAP recordings as rosbag2 writes them: the writer, the reader, schemas and QoS metadata."""
