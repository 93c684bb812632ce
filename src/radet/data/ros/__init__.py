"""ROS 2 recordings (MCAP files, rosbag2 folders) as radar sweeps: messages, transforms, field layouts."""
