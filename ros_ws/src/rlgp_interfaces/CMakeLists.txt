cmake_minimum_required(VERSION 3.8)
project(rlgp_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PlanMetrics.msg"
  "msg/Plan.msg"
  "msg/SimState.msg"
  "srv/HeuristicCost.srv"
  "srv/HeuristicCostBatch.srv"
  "srv/GetWaypoints.srv"
  "srv/GraphStats.srv"
  "srv/LoadWorld.srv"
  "action/PlanTask.action"
  "action/ExecutePlan.action"
  DEPENDENCIES geometry_msgs trajectory_msgs builtin_interfaces action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
