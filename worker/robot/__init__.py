"""The real-robot worker (a ROS 2 robot over zenoh) and its stand-in robot."""
