cmake_minimum_required(VERSION 3.16)
project(sqpd_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Superquadric.msg"
  "msg/SuperquadricArray.msg"
  "msg/Push.msg"
  "msg/ExecutedPush.msg"
  "srv/PredictPush.srv"
  "srv/ResetScene.srv"
  "action/RunTask.action"
  "action/ExecutePush.action"
  "action/MoveGripper.action"
  "action/ExecuteGrasp.action"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
