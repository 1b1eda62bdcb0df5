"""Episode bags (rosbag2/MCAP) and dataset folders: writing, reading, caching."""
