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

  <build_depend>message_generation</build_depend>
  <depend>std_msgs</depend>
  <depend>rosbag_storage</depend>
  <depend>roscpp</depend>
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>dynamic_reconfigure</depend>
  <depend>diagnostic_updater</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>tf2</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_geometry_msgs</depend>
  <depend>eigen</depend>
  <depend>libopencv-dev</depend>
  <!-- MRPT 2.x (CKalmanFilterCapable): Debian's libmrpt-bayes-dev, ros-noetic-mrpt2 on Noetic -->
  <depend>mrpt2</depend>
  <exec_depend>message_runtime</exec_depend>
  <!-- Python tools: simulator, training, evaluation -->
  <exec_depend>rosbag</exec_depend>
  <exec_depend>rviz</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <test_depend>rosunit</test_depend>
  <test_depend>rostest</test_depend>
  <test_depend>roslaunch</test_depend>
  <test_depend>gtest</test_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>
</package>
