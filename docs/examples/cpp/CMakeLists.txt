cmake_minimum_required(VERSION 3.18)
project(pose_from_box CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(padpose REQUIRED)  # libpadpose-dev, or `cmake --install build --prefix DIR` + CMAKE_PREFIX_PATH=DIR
add_executable(pose_from_box main.cpp)
target_link_libraries(pose_from_box PRIVATE padpose::padpose)
