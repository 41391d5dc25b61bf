"""rosbag2 (MCAP) files: writing, reading, repair, and a run's data as arrays."""
