# Sanitizer build of the ROS-free core, outside catkin, with clang: every core gtest with
# ASan + UBSan, and the libFuzzer harness of the pipeline. Driven by scripts/dev/sanitizers:
#   cmake -S test/sanitizers -B BUILD -DCMAKE_CXX_COMPILER=clang++-14 && cmake --build BUILD
# Only what those tests need: the core once (shared by the gtests and the fuzzer), the gtests'
# main once, each gtest, the harness. Line tables only for the debug information: the
# sanitizers' reports keep their functions, files and lines, the build takes less time.
# The core is built -O2 as before; the gtests' own code -O0 (instrumented the same, less
# than half the compile time; UBSan's object-size check needs -O1 and is left to ASan there).
cmake_minimum_required(VERSION 3.10)
project(uwb_novelty_ekf_sanitizers CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -gline-tables-only -DNDEBUG")
endif()
get_filename_component(REPO ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)

find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core dnn)
find_package(mrpt-bayes REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(GTest REQUIRED)
find_package(Threads REQUIRED)

set(SANITIZE -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
# The same sources as the catkin target uwb_novelty_ekf_core.
file(GLOB_RECURSE CORE_SOURCES ${REPO}/src/core/*.cpp)

add_library(core_sanitized STATIC ${CORE_SOURCES})
target_include_directories(core_sanitized PUBLIC ${REPO}/include)
# Two translation units and the odometry filters', as the catkin target.
set_target_properties(core_sanitized PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 14)
set_source_files_properties(${REPO}/src/core/filters/odometry_ekf.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
target_link_libraries(core_sanitized PUBLIC mrpt::bayes Eigen3::Eigen opencv_core opencv_dnn ${YAML_CPP_LIBRARIES})
target_compile_options(core_sanitized PUBLIC ${SANITIZE})
target_link_options(core_sanitized PUBLIC ${SANITIZE})
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  # libFuzzer's coverage instrumentation of the core, for the harness; in the gtests its
  # callbacks are the sanitizer runtime's (no-ops): the same core serves both.
  target_compile_options(core_sanitized PRIVATE -fsanitize=fuzzer-no-link)
endif()

add_library(gtest_main_sanitized STATIC ${REPO}/test/core/gtest_main.cpp)
target_link_libraries(gtest_main_sanitized PUBLIC core_sanitized GTest::gtest Threads::Threads)

file(GLOB CORE_TESTS ${REPO}/test/core/test_*.cpp)
set(first_test "")
foreach(src ${CORE_TESTS})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} gtest_main_sanitized)
  target_compile_options(${name} PRIVATE -O0)
  target_compile_definitions(${name} PRIVATE UWB_TEST_DATA_DIR="${REPO}/test/data" UWB_MODELS_DIR="${REPO}/models")
  # The headers every gtest parses (gtest, Eigen, the pipeline with MRPT's filter) and
  # their templates, compiled once for all of them (CMake >= 3.16).
  if(COMMAND target_precompile_headers)
    if(first_test)
      target_precompile_headers(${name} REUSE_FROM ${first_test})
    else()
      set(first_test ${name})
      target_precompile_headers(${name} PRIVATE <gtest/gtest.h> <Eigen/Dense>
        ${REPO}/include/uwb_novelty_ekf/pipeline/pipeline.h)
      if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
        target_compile_options(${name} PRIVATE -fpch-instantiate-templates)
      endif()
    endif()
  endif()
endforeach()

if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  # The libFuzzer harness of the pipeline.
  add_executable(fuzz_pipeline ${REPO}/test/fuzz/fuzz_pipeline.cpp)
  target_link_libraries(fuzz_pipeline core_sanitized)
  target_compile_options(fuzz_pipeline PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_pipeline PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(fuzz_pipeline PRIVATE UWB_MODELS_DIR="${REPO}/models")
endif()
