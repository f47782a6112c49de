cmake_minimum_required(VERSION 3.16)
project(npe_control LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# Optional sanitizer build (scripts/test uses it for a second, instrumented build).
set(NPE_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined or thread")
if(NPE_SANITIZE)
  add_compile_options(-fsanitize=${NPE_SANITIZE} -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${NPE_SANITIZE})
endif()
# Optional instruction set for the deployment machine (default: the distribution's x86-64
# baseline, SSE2). E.g. -DNPE_MARCH=native or x86-64-v3 (AVX2 + FMA): every target of this
# package is compiled with it, so Eigen's alignment agrees across our libraries; binaries
# then run only on CPUs that have it. README "Measured" gives the effect.
set(NPE_MARCH "" CACHE STRING "Value of -march for this package, e.g. native or x86-64-v3")
if(NPE_MARCH)
  add_compile_options(-march=${NPE_MARCH})
endif()

find_package(catkin REQUIRED COMPONENTS
  roscpp std_msgs std_srvs geometry_msgs nav_msgs trajectory_msgs visualization_msgs tf2_ros
  diagnostic_msgs message_generation)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(NLopt CONFIG REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(urdfdom REQUIRED)
find_package(Simbody REQUIRED)

add_message_files(FILES ControllerStatus.msg)
generate_messages(DEPENDENCIES std_msgs)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES npe_control_core npe_control_sim
  CATKIN_DEPENDS roscpp std_msgs geometry_msgs nav_msgs trajectory_msgs visualization_msgs
                 tf2_ros diagnostic_msgs message_runtime
  DEPENDS urdfdom)

# ---------------------------------------------------------------------------
# Core library: the algorithm. Never links roscpp.
# ---------------------------------------------------------------------------
add_library(npe_control_core
  src/core/settings.cpp
  src/core/yaml_util.cpp
  src/core/file_util.cpp
  src/core/vehicle.cpp
  src/core/model.cpp
  src/core/condensing.cpp
  src/core/mpc_problem.cpp
  src/core/local_qp.cpp
  src/core/local_law.cpp
  src/core/validity.cpp
  src/core/controller_table.cpp
  src/core/table_file.cpp
  src/core/table_saver.cpp
  src/core/table_tools.cpp
  src/core/npe_scheduler.cpp
  src/core/controller.cpp
  src/core/supervisor.cpp
  src/core/health.cpp
  src/core/reference.cpp
  src/core/nmpc_controller.cpp
  src/core/linear_mpc.cpp
  src/core/local_intermediate.cpp
  src/core/pd_controller.cpp
  src/core/disturbance_observer.cpp
  src/core/riccati.cpp
  src/core/qp_solver.cpp
  src/core/qp_file.cpp
  src/core/nlp.cpp
  src/core/timing.cpp
)
target_include_directories(npe_control_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> ${urdfdom_INCLUDE_DIRS})
target_link_libraries(npe_control_core PUBLIC Eigen3::Eigen NLopt::nlopt yaml-cpp
  ${urdfdom_LIBRARIES})
target_compile_definitions(npe_control_core PUBLIC EIGEN_MPL2_ONLY
  PRIVATE NPE_DEFAULT_CONFIG_DIR="${CMAKE_CURRENT_SOURCE_DIR}/config")

# ---------------------------------------------------------------------------
# Simulator library (Simbody). Never links roscpp.
# ---------------------------------------------------------------------------
set(NPE_SIM_SOURCES
  src/sim/quadrotor_plant.cpp
  src/sim/scenario.cpp
  src/sim/flight_metrics.cpp
)
add_library(npe_control_sim ${NPE_SIM_SOURCES})
# Debian builds Simbody without NDEBUG, and SimTK::StateImpl's layout depends on it
# (debug-only members): code that includes Simbody headers must not define NDEBUG, or
# inline Simbody code reads the wrong offsets (a segfault in realizeTopology was seen).
# Only quadrotor_plant.cpp includes Simbody (pimpl), so only it is compiled this way.
set_source_files_properties(src/sim/quadrotor_plant.cpp PROPERTIES COMPILE_OPTIONS "-UNDEBUG")
target_include_directories(npe_control_sim PUBLIC ${Simbody_INCLUDE_DIR})
target_link_libraries(npe_control_sim PUBLIC npe_control_core ${Simbody_LIBRARIES})

# ---------------------------------------------------------------------------
# Command-line tools (no ROS master needed)
# ---------------------------------------------------------------------------
add_executable(npe_qp_solve src/tools/npe_qp_solve.cpp)
target_link_libraries(npe_qp_solve npe_control_core)
add_executable(npe_eval src/tools/npe_eval.cpp)
target_link_libraries(npe_eval npe_control_sim)
add_executable(npe_table src/tools/npe_table.cpp)
target_link_libraries(npe_table npe_control_core)

find_package(benchmark QUIET)
if(benchmark_FOUND)
  add_executable(npe_microbench src/tools/bench/bench_main.cpp src/tools/bench/bench_core.cpp
    src/tools/bench/bench_qp.cpp src/tools/bench/bench_controllers.cpp
    src/tools/bench/bench_table.cpp src/tools/bench/bench_sim.cpp)
  target_link_libraries(npe_microbench npe_control_sim benchmark::benchmark)
  target_compile_definitions(npe_microbench PRIVATE
    NPE_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
    NPE_QP_TESTSET_DIR="${CMAKE_CURRENT_SOURCE_DIR}/test/data/qp_testset")
else()
  message(WARNING "Google Benchmark (libbenchmark-dev) not found: npe_microbench is not built")
endif()

install(TARGETS npe_control_core npe_control_sim npe_qp_solve npe_eval npe_table
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(DIRECTORY include/npe_control/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(DIRECTORY config launch DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

# ---------------------------------------------------------------------------
# Tests (gtest, no roscore). Paths to data are passed as compile definitions.
# ---------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  set(NPE_TEST_DEFS
    NPE_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
    NPE_QP_TESTSET_DIR="${CMAKE_CURRENT_SOURCE_DIR}/test/data/qp_testset")
  function(npe_add_core_test name)
    catkin_add_gtest(${name} ${ARGN})
    if(TARGET ${name})
      target_link_libraries(${name} npe_control_core gtest_main)
      target_compile_definitions(${name} PRIVATE ${NPE_TEST_DEFS})
    endif()
  endfunction()
  npe_add_core_test(test_settings test/core/test_settings.cpp)
  npe_add_core_test(test_model test/core/test_model.cpp)
  npe_add_core_test(test_qp_solver test/core/test_qp_solver.cpp)
  npe_add_core_test(test_nlp test/core/test_nlp.cpp)
  npe_add_core_test(test_local_law test/core/test_local_law.cpp)
  npe_add_core_test(test_local_intermediate test/core/test_local_intermediate.cpp)
  npe_add_core_test(test_table_query test/core/test_table_query.cpp)
  npe_add_core_test(test_table_saver test/core/test_table_saver.cpp)
  npe_add_core_test(test_scheduler test/core/test_scheduler.cpp)
  npe_add_core_test(test_linear_mpc test/core/test_linear_mpc.cpp)
  npe_add_core_test(test_pd_controller test/core/test_pd_controller.cpp)
  npe_add_core_test(test_disturbance_observer test/core/test_disturbance_observer.cpp)
  npe_add_core_test(test_table_crash test/core/test_table_crash.cpp)
  npe_add_core_test(test_reference test/core/test_reference.cpp)
  npe_add_core_test(test_controller test/core/test_controller.cpp)
  npe_add_core_test(test_supervisor test/core/test_supervisor.cpp)
  npe_add_core_test(test_rate_loop test/core/test_rate_loop.cpp)
  npe_add_core_test(test_health test/core/test_health.cpp)
  npe_add_core_test(test_table_tools test/core/test_table_tools.cpp)
  if(TARGET test_table_tools)
    add_dependencies(test_table_tools npe_table)
    target_compile_definitions(test_table_tools PRIVATE NPE_TABLE_BIN="$<TARGET_FILE:npe_table>")
  endif()

  catkin_add_gtest(test_sim test/sim/test_sim.cpp)
  if(TARGET test_sim)
    target_link_libraries(test_sim npe_control_sim gtest_main)
    target_compile_definitions(test_sim PRIVATE ${NPE_TEST_DEFS})
  endif()
  catkin_add_gtest(test_flight_metrics test/sim/test_flight_metrics.cpp)
  if(TARGET test_flight_metrics)
    target_link_libraries(test_flight_metrics npe_control_sim gtest_main)
    target_compile_definitions(test_flight_metrics PRIVATE ${NPE_TEST_DEFS})
  endif()
  catkin_add_gtest(test_screening_flights test/sim/test_screening_flights.cpp)
  if(TARGET test_screening_flights)
    target_link_libraries(test_screening_flights npe_control_sim gtest_main)
    target_compile_definitions(test_screening_flights PRIVATE ${NPE_TEST_DEFS})
  endif()
  catkin_add_gtest(test_eval test/sim/test_eval.cpp)
  if(TARGET test_eval)
    add_dependencies(test_eval npe_eval npe_table)
    target_link_libraries(test_eval gtest_main)
    target_compile_definitions(test_eval PRIVATE ${NPE_TEST_DEFS}
      NPE_EVAL_BIN="$<TARGET_FILE:npe_eval>" NPE_TABLE_BIN="$<TARGET_FILE:npe_table>")
  endif()
endif()

# ==== ROS layer (nodes, rostests) BEGIN ====
# Thin nodes around the core and sim libraries (src/node), their rostests (test/ros).
find_package(roslib REQUIRED)         # ros::package::getPath
find_package(rosgraph_msgs REQUIRED)  # /clock
set(NPE_NODE_INCLUDES ${catkin_INCLUDE_DIRS} ${roslib_INCLUDE_DIRS} ${rosgraph_msgs_INCLUDE_DIRS})
set(NPE_NODE_LIBS ${catkin_LIBRARIES} ${roslib_LIBRARIES})

add_library(npe_control_conversions src/node/conversions.cpp src/node/params.cpp)
target_include_directories(npe_control_conversions PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> ${NPE_NODE_INCLUDES})
target_link_libraries(npe_control_conversions PUBLIC npe_control_core ${NPE_NODE_LIBS})

# npe_controller's parts around the core: parameters, input hand-over, status, markers,
# diagnostics, paths, services, periodic log.
add_library(npe_control_node src/node/controller_params.cpp src/node/inputs.cpp
  src/node/status.cpp src/node/markers.cpp src/node/diagnostics.cpp src/node/paths.cpp
  src/node/service_requests.cpp src/node/log_feed.cpp)
target_link_libraries(npe_control_node PUBLIC npe_control_conversions)
add_dependencies(npe_control_node ${${PROJECT_NAME}_EXPORTED_TARGETS} ${catkin_EXPORTED_TARGETS})

function(npe_add_node name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} npe_control_conversions ${ARGN} ${NPE_NODE_LIBS})
  add_dependencies(${name} ${${PROJECT_NAME}_EXPORTED_TARGETS} ${catkin_EXPORTED_TARGETS})
endfunction()
npe_add_node(npe_controller src/node/npe_controller_node.cpp npe_control_node)
npe_add_node(quadrotor_sim src/node/quadrotor_sim_node.cpp npe_control_sim)
npe_add_node(reference_player src/node/reference_player_node.cpp npe_control_sim)
add_custom_target(npe_nodes DEPENDS npe_controller quadrotor_sim reference_player)

# npe_replay: a recorded flight through the node's path, no ROS master (rosbag's storage API).
# Debian's rosbag_storage config loads ROS 2's pluginlib and ament_cmake, whose templates run
# Python3_EXECUTABLE (scripts/build passes /usr/bin/python3: doc/ros_on_debian.md
# "rosbag_storage pulls in ament").
find_package(rosbag_storage REQUIRED)
add_library(npe_control_replay src/node/replay.cpp)
target_include_directories(npe_control_replay PUBLIC ${rosbag_storage_INCLUDE_DIRS})
target_link_libraries(npe_control_replay PUBLIC npe_control_node ${rosbag_storage_LIBRARIES})
add_executable(npe_replay src/tools/npe_replay.cpp)
target_link_libraries(npe_replay npe_control_replay)

catkin_install_python(PROGRAMS scripts/analyze_bag.py test/ros/flight_checks.py
  DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(TARGETS npe_control_conversions npe_control_node npe_control_replay npe_controller
  quadrotor_sim reference_player npe_replay
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

if(CATKIN_ENABLE_TESTING)
  # Conversions: plain gtest, no roscore.
  catkin_add_gtest(test_conversions test/ros/test_conversions.cpp)
  if(TARGET test_conversions)
    target_link_libraries(test_conversions npe_control_conversions gtest_main)
  endif()
  catkin_add_gtest(test_params test/ros/test_params.cpp)
  if(TARGET test_params)
    target_link_libraries(test_params npe_control_conversions gtest_main)
  endif()
  catkin_add_gtest(test_node_parts test/ros/test_node_parts.cpp)
  if(TARGET test_node_parts)
    target_link_libraries(test_node_parts npe_control_node gtest_main)
    target_compile_definitions(test_node_parts PRIVATE ${NPE_TEST_DEFS})
  endif()
  # Header-only hand-overs of the node (no roscpp): also built and run under TSan.
  catkin_add_gtest(test_realtime_buffer test/ros/test_realtime_buffer.cpp)
  if(TARGET test_realtime_buffer)
    target_link_libraries(test_realtime_buffer gtest_main pthread)
    target_include_directories(test_realtime_buffer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
  endif()
  catkin_add_gtest(test_realtime_publisher test/ros/test_realtime_publisher.cpp)
  if(TARGET test_realtime_publisher)
    target_link_libraries(test_realtime_publisher gtest_main pthread)
    target_include_directories(test_realtime_publisher PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
  endif()
  catkin_add_gtest(test_replay test/ros/test_replay.cpp)
  if(TARGET test_replay)
    target_link_libraries(test_replay npe_control_replay npe_control_sim gtest_main)
    target_compile_definitions(test_replay PRIVATE ${NPE_TEST_DEFS})
  endif()
  # rostests: each launches the real nodes (run them one at a time: they measure rates).
  find_package(rostest REQUIRED)
  set(NPE_ROSTEST_DEPS npe_controller quadrotor_sim reference_player)
  add_rostest(test/ros/hover.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/rate_and_analysis.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/takeoff_land_learn.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/takeoff_land_reuse.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/bad_input.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/deadline_stress.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/observer_mismatch.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/yaw_odometry.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/diagnostics.test DEPENDENCIES ${NPE_ROSTEST_DEPS})
  add_rostest(test/ros/replay.test DEPENDENCIES ${NPE_ROSTEST_DEPS} npe_replay)
endif()
# ==== ROS layer END ====
