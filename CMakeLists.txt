cmake_minimum_required(VERSION 3.10)
project(uwb_novelty_ekf)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor)

find_package(catkin REQUIRED COMPONENTS
  diagnostic_msgs diagnostic_updater dynamic_reconfigure geometry_msgs message_generation nav_msgs nodelet pluginlib
  rosbag_storage roscpp roslib sensor_msgs std_msgs std_srvs tf2 tf2_geometry_msgs tf2_ros visualization_msgs)
catkin_python_setup()
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core dnn)
find_package(mrpt-bayes REQUIRED)
# yaml-cpp: Debian 12 ships 0.7 (target yaml-cpp), focal 0.6 (YAML_CPP_* variables only).
find_package(yaml-cpp REQUIRED)
find_package(Boost REQUIRED COMPONENTS program_options)  # the tools' command lines

include_directories(include)
include_directories(SYSTEM ${catkin_INCLUDE_DIRS})

add_message_files(FILES AnchorRange.msg ErrorEstimates.msg NoveltyScores.msg UwbRanges.msg)
generate_messages(DEPENDENCIES std_msgs)
generate_dynamic_reconfigure_options(cfg/NoveltyEkf.cfg)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES uwb_novelty_ekf_core uwb_novelty_ekf_ros
  CATKIN_DEPENDS diagnostic_msgs diagnostic_updater dynamic_reconfigure geometry_msgs message_runtime nav_msgs nodelet roscpp
    roslib sensor_msgs std_msgs std_srvs tf2 tf2_ros visualization_msgs
  DEPENDS EIGEN3 OpenCV
)

# ---------------------------------------------------------------------------
# ROS-free core: anchors, mapping functions, autoencoder runner, MRPT EKF,
# per-message pipeline, configuration file. Links MRPT, Eigen and OpenCV only.
# ---------------------------------------------------------------------------
add_library(uwb_novelty_ekf_core
  # configuration: the parameter table and the YAML file reader
  src/core/configuration/config_file.cpp
  src/core/configuration/parameters.cpp
  src/core/configuration/yaml_values.cpp
  # filters: the MRPT filters and their shared scalar update
  src/core/filters/mrpt_1x1_instantiation.cpp
  src/core/filters/odometry_ekf.cpp
  src/core/filters/range_ekf.cpp
  src/core/filters/scalar_range_filter.cpp
  # geometry: anchors, trilateration, least squares, the base frame
  src/core/geometry/anchors.cpp
  src/core/geometry/base_frame.cpp
  src/core/geometry/least_squares_fix.cpp
  src/core/geometry/trilateration.cpp
  # novelty: the autoencoder runner and the maps
  src/core/novelty/autoencoder.cpp
  src/core/novelty/novelty_mapping.cpp
  # pipeline: its stages and the class that orders them
  src/core/pipeline/base_tracker.cpp
  src/core/pipeline/health.cpp
  src/core/pipeline/initialiser.cpp
  src/core/pipeline/motion_models.cpp
  src/core/pipeline/novelty_scorer.cpp
  src/core/pipeline/pipeline.cpp
  src/core/pipeline/pipeline_types.cpp
  src/core/pipeline/range_intake.cpp
  src/core/pipeline/range_weighting.cpp
  src/core/pipeline/running_mean.cpp
  src/core/pipeline/statistics.cpp
  src/core/pipeline/drift_monitor.cpp
  src/core/pipeline/range_curvature.cpp
)
if(YAML_CPP_INCLUDE_DIR)
  target_include_directories(uwb_novelty_ekf_core SYSTEM PUBLIC ${YAML_CPP_INCLUDE_DIR})
endif()
target_link_libraries(uwb_novelty_ekf_core PUBLIC mrpt::bayes Eigen3::Eigen opencv_core opencv_dnn ${YAML_CPP_LIBRARIES})
set_target_properties(uwb_novelty_ekf_core PROPERTIES POSITION_INDEPENDENT_CODE ON
  # Compiled as two translation units and odometry_ekf.cpp (CMake >= 3.16; older ones compile file by file): the
  # MRPT, Eigen and yaml-cpp templates each file instantiates are compiled once per half
  # instead of once per file, a third of the core's compile time, one half per core.
  UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 14)
# The odometry filters' instantiations (four filters over MRPT's, half of the core's compile)
# compile by themselves, beside the two halves: the core's longest unit halves.
set_source_files_properties(src/core/filters/odometry_ekf.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)

# ---------------------------------------------------------------------------
# ROS layer: one wrapper class over the core, driven by the nodelet and the node
# ---------------------------------------------------------------------------
add_library(uwb_novelty_ekf_ros src/ros/novelty_ekf_ros.cpp src/ros/diagnostics.cpp src/ros/error_estimates.cpp
  src/ros/estimate_messages.cpp src/ros/estimate_publisher.cpp src/ros/markers.cpp src/ros/parameters.cpp
  src/ros/range_stream.cpp src/ros/robot_frames.cpp)
target_link_libraries(uwb_novelty_ekf_ros uwb_novelty_ekf_core ${catkin_LIBRARIES})
add_dependencies(uwb_novelty_ekf_ros ${PROJECT_NAME}_generate_messages_cpp ${PROJECT_NAME}_gencfg)

add_library(uwb_novelty_ekf_nodelet src/ros/novelty_ekf_nodelet.cpp)
target_link_libraries(uwb_novelty_ekf_nodelet uwb_novelty_ekf_ros ${catkin_LIBRARIES})

add_executable(novelty_ekf_node src/ros/novelty_ekf_node.cpp)
target_link_libraries(novelty_ekf_node uwb_novelty_ekf_ros ${catkin_LIBRARIES})

install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
install(DIRECTORY launch_files DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

# ---------------------------------------------------------------------------
# Command-line tools (rosrun uwb_novelty_ekf TOOL --help)
# ---------------------------------------------------------------------------
add_executable(score_ranges src/tools/score_ranges.cpp)
target_link_libraries(score_ranges uwb_novelty_ekf_core Boost::program_options)

add_executable(list_parameters src/tools/list_parameters.cpp)
target_link_libraries(list_parameters uwb_novelty_ekf_core Boost::program_options)

add_executable(replay_bag src/tools/replay_bag.cpp)
# uwb_novelty_ekf_ros for errorEstimatesMessage: its CSV of the error states is the topic's.
target_link_libraries(replay_bag uwb_novelty_ekf_ros ${catkin_LIBRARIES} Boost::program_options)
add_dependencies(replay_bag ${PROJECT_NAME}_generate_messages_cpp)

catkin_install_python(PROGRAMS scripts/driver_adapter scripts/evaluate scripts/import_dataset scripts/make_default_models scripts/recalibrate scripts/simulate scripts/train_autoencoder
  DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

install(TARGETS uwb_novelty_ekf_core uwb_novelty_ekf_ros uwb_novelty_ekf_nodelet novelty_ekf_node score_ranges replay_bag
  list_parameters
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(DIRECTORY include/${PROJECT_NAME}/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(DIRECTORY cfg models DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

# ---------------------------------------------------------------------------
# Benchmark (Google Benchmark): its own target, not built by default and not a
# test.  `catkin_make uwb_novelty_ekf_benchmark` (or `make` of that target).
# ---------------------------------------------------------------------------
find_package(benchmark QUIET)
if(benchmark_FOUND)
  add_executable(uwb_novelty_ekf_benchmark EXCLUDE_FROM_ALL test/benchmark/pipeline_benchmark.cpp
    test/benchmark/mrpt_batch_benchmark.cpp)
  target_link_libraries(uwb_novelty_ekf_benchmark uwb_novelty_ekf_core benchmark::benchmark)
  target_compile_definitions(uwb_novelty_ekf_benchmark PRIVATE
    UWB_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/test/data")
  install(TARGETS uwb_novelty_ekf_benchmark OPTIONAL RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()

# ---------------------------------------------------------------------------
# Tests (no ROS master needed for the gtests)
# ---------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  # The gtests' main(), compiled once for all of them; the tests' own code at -Og (the
  # library they test is the Release build): about a third less compile time.
  add_library(uwb_gtest_main STATIC EXCLUDE_FROM_ALL test/core/gtest_main.cpp)
  target_link_libraries(uwb_gtest_main PUBLIC ${GTEST_LIBRARIES})
  set_target_properties(uwb_gtest_main PROPERTIES ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set(UWB_CORE_TESTS
    test_anchors test_novelty_mapping test_trilateration test_range_ekf test_odometry_ekf
    test_autoencoder test_pipeline test_pipeline_odometry test_config_file test_base_frame
    test_stages_intake test_stages_novelty test_stages_filter test_pipeline_stream test_drift_monitor
    test_range_curvature test_range_error_states test_odometry_error_states)
  foreach(t ${UWB_CORE_TESTS})
    catkin_add_gtest(${t} test/core/${t}.cpp)
    target_link_libraries(${t} uwb_gtest_main uwb_novelty_ekf_core)
    target_compile_options(${t} PRIVATE -Og)
    target_compile_definitions(${t} PRIVATE UWB_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/test/data"
      UWB_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
  endforeach()

  # The ROS layer's parameter adapter, marker builder and error states' outputs (no master needed).
  foreach(t parameters markers error_estimates)
    catkin_add_gtest(test_ros_${t} test/ros/test_${t}.cpp)
    target_link_libraries(test_ros_${t} uwb_gtest_main uwb_novelty_ekf_ros)
    target_compile_options(test_ros_${t} PRIVATE -Og)
  endforeach()

  # rostests: real nodelet manager / node, bag playback, live bad input, reconfiguration.
  find_package(rostest REQUIRED)
  find_package(roslaunch REQUIRED)
  roslaunch_add_file_check(launch_files)
  roslaunch_add_file_check(test/rostest/side_by_side.launch)
  roslaunch_add_file_check(test/rostest/error_estimates.launch)
  foreach(t anchors_from_tf bag_playback_nodelet bag_playback_node driver_adapter drift_diagnostics fault_suite live_input model_errors model_swap odom_frame odometry_faults odometry_playback parameters perturbed_playback range_input robot_chain stream_faults
      output_rates respawn_model_swap stamp_ahead error_estimates_nodelet error_estimates_node)
    add_rostest(test/rostest/${t}.test DEPENDENCIES uwb_novelty_ekf_nodelet novelty_ekf_node)
  endforeach()

  # Python tests (simulator, training, the PyTorch -> ONNX -> C++ runner cross-check), with
  # the devel space's environment (generated messages) and Debian's python3.
  catkin_run_tests_target(pytest python pytest-python.xml
    COMMAND "env UWB_TOOLS_DIR=${CATKIN_DEVEL_PREFIX}/lib/${PROJECT_NAME} /usr/bin/python3 -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/test/python --junitxml=${CATKIN_TEST_RESULTS_DIR}/${PROJECT_NAME}/pytest-python.xml"
    DEPENDENCIES score_ranges replay_bag list_parameters)
endif()
