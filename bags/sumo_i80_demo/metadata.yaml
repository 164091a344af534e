rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 39900000000
  files:
  - duration:
      nanoseconds: 39900000000
    message_count: 800
    path: sumo_i80_demo.mcap
    starting_time:
      nanoseconds_since_epoch: 60000000000
  message_count: 800
  relative_file_paths:
  - sumo_i80_demo.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 60000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 400
    topic_metadata:
      name: /tracked_objects
      offered_qos_profiles: []
      serialization_format: cdr
      type: lc_predictor_msgs/msg/TrackedObjectArray
      type_description_hash: 
        RIHS01_1ee4f788b337c01f0ddd611058c68e4cbe0b8521f85d5db847c62cd2599db08e
  - message_count: 400
    topic_metadata:
      name: /lane_change_labels
      offered_qos_profiles: []
      serialization_format: cdr
      type: lc_predictor_msgs/msg/LaneChangeLabelArray
      type_description_hash: 
        RIHS01_4f1872a8a0bc8bb135e4e884b1d527b7c26d5742bdf8aa77da43812503b29813
  version: 9
