# Sanitizer build of the ROS-free core, outside catkin, with clang: every core gtest with
# ASan + UBSan, and the libFuzzer harness of the pipeline. Driven by scripts/dev/sanitizers:
#   cmake -S test/sanitizers -B BUILD -DCMAKE_CXX_COMPILER=clang++-14 && cmake --build BUILD
cmake_minimum_required(VERSION 3.10)
project(uwb_novelty_ekf_sanitizers CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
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
target_link_libraries(core_sanitized PUBLIC mrpt::bayes Eigen3::Eigen opencv_core opencv_dnn ${YAML_CPP_LIBRARIES})
target_compile_options(core_sanitized PUBLIC ${SANITIZE})
target_link_options(core_sanitized PUBLIC ${SANITIZE})

file(GLOB CORE_TESTS ${REPO}/test/core/test_*.cpp)
foreach(src ${CORE_TESTS})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} ${REPO}/test/core/gtest_main.cpp)
  target_link_libraries(${name} core_sanitized GTest::gtest Threads::Threads)
  target_compile_definitions(${name} PRIVATE UWB_TEST_DATA_DIR="${REPO}/test/data" UWB_MODELS_DIR="${REPO}/models")
endforeach()

if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  # libFuzzer harness: the core built once more with fuzzer instrumentation.
  add_library(core_fuzz STATIC ${CORE_SOURCES})
  target_include_directories(core_fuzz PUBLIC ${REPO}/include)
  target_link_libraries(core_fuzz PUBLIC mrpt::bayes Eigen3::Eigen opencv_core opencv_dnn ${YAML_CPP_LIBRARIES})
  target_compile_options(core_fuzz PUBLIC ${SANITIZE} -fsanitize=fuzzer-no-link)
  add_executable(fuzz_pipeline ${REPO}/test/fuzz/fuzz_pipeline.cpp)
  target_link_libraries(fuzz_pipeline core_fuzz)
  target_compile_options(fuzz_pipeline PRIVATE ${SANITIZE} -fsanitize=fuzzer)
  target_link_options(fuzz_pipeline PRIVATE ${SANITIZE} -fsanitize=fuzzer)
  target_compile_definitions(fuzz_pipeline PRIVATE UWB_MODELS_DIR="${REPO}/models")
endif()
