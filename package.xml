<?xml version="1.0"?>
<package format="3">
  <name>uwb_novelty_ekf</name>
  <version>0.1.0</version>
  <description>
    UWB range localization for ground robots that stays accurate under NLoS and multipath:
    an autoencoder's per-anchor novelty score sets each range's variance and bias in the
    correction step of a constant-velocity EKF (MRPT), after Albertin et al., "Adaptive
    Robot Localization with Ultra-wideband Novelty Detection".
  </description>
  <maintainer email="maintainers@uwb-novelty-ekf.org">uwb_novelty_ekf maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <buildtool_depend>python3-setuptools</buildtool_depend>

  <!-- Every key resolves on Noetic / Ubuntu 20.04 (focal) and on Debian 12; README.md,
       Dependencies, says how each was checked. -->
  <build_depend>message_generation</build_depend>
  <depend>roscpp</depend>
  <depend>roslib</depend>               <!-- ros::package: package:// model paths -->
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>dynamic_reconfigure</depend>
  <depend>diagnostic_updater</depend>
  <depend>diagnostic_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>sensor_msgs</depend>          <!-- sensor_msgs/Range input -->
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>           <!-- ~reload_model (Trigger) -->
  <depend>visualization_msgs</depend>
  <depend>tf2</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_geometry_msgs</depend>
  <depend>rosbag_storage</depend>       <!-- replay_bag -->
  <depend>eigen</depend>
  <depend>libopencv-dev</depend>
  <depend>boost</depend>              <!-- program_options: the tools' command lines -->
  <depend>yaml-cpp</depend>           <!-- the configuration and the sidecar -->
  <!-- MRPT 2.x (CKalmanFilterCapable): ros-noetic-mrpt2 on Noetic; Debian's libmrpt-bayes-dev -->
  <depend>mrpt2</depend>
  <exec_depend>message_runtime</exec_depend>
  <!-- Python tools (simulator, evaluation, dataset import) and the rostests' nodes -->
  <exec_depend>rospy</exec_depend>
  <exec_depend>genpy</exec_depend>      <!-- driver_adapter: message classes from their definitions -->
  <exec_depend>rosbag</exec_depend>
  <exec_depend>rosbash</exec_depend>    <!-- rosrun -->
  <exec_depend>rviz</exec_depend>       <!-- demo.launch -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <!-- Training (train_autoencoder, make_default_models) also needs PyTorch and ONNX, which
       rosdep has no key for on focal: they are not declared here, so that rosdep install
       for the nodelet never needs them. See README.md, Training requirements
       (requirements-training.txt for pip; Debian: python3-torch python3-onnx). -->

  <test_depend>rosunit</test_depend>
  <test_depend>rostest</test_depend>
  <test_depend>roslaunch</test_depend>
  <test_depend>gtest</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-catkin-lint</test_depend>
  <export>
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>
</package>
