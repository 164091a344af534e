cmake_minimum_required(VERSION 3.8)
project(lc_predictor_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TrackedObject.msg"
  "msg/TrackedObjectArray.msg"
  "msg/MapObject.msg"
  "msg/MapObjectArray.msg"
  "msg/NeighbourhoodArray.msg"
  "msg/DrivingCharacteristics.msg"
  "msg/DrivingCharacteristicsArray.msg"
  "msg/LaneChangePrediction.msg"
  "msg/LaneChangePredictionArray.msg"
  "msg/LaneChangeLabel.msg"
  "msg/LaneChangeLabelArray.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
