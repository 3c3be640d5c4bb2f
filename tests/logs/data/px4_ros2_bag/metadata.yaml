rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths:
    - px4_ros2_bag_0.mcap
  message_count: 623
