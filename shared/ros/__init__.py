"""ROS 2 over zenoh without ROS: CDR messages, key expressions, rmw_zenoh's graph and attachments."""
