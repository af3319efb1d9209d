"""The rclpy layer: the `sim` node, its topic table, message builders and the publisher thread."""
