"""Workers: the zenoh serving loop and its backends (simulator; real robot over ROS 2)."""
