"""Episodes on disk: bags (rosbag2/MCAP), dataset folders and their cache, `info`, `replay`, the
export to a LeRobotDataset, and the Rerun layout episodes are shown in. Imports `sim` and `utils`.
"""
