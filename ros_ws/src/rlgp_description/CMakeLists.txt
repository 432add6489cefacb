cmake_minimum_required(VERSION 3.8)
project(rlgp_description NONE)

find_package(ament_cmake REQUIRED)

# Data only: users find it through the ament index (share/rlgp_description/{config,urdf}).
install(DIRECTORY config urdf DESTINATION share/${PROJECT_NAME})

ament_package()
