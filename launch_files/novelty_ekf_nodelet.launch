<!-- The Nov-EKF nodelet, in its own manager or loaded into an existing one.
     roslaunch uwb_novelty_ekf novelty_ekf_nodelet.launch manager:=/my_robot/nodelet_manager -->
<launch>
  <arg name="config" default="$(find uwb_novelty_ekf)/models/lab_6_anchors_config.yaml"
       doc="configuration file (README.md, Configuration)"/>
  <arg name="model" default="$(find uwb_novelty_ekf)/models/lab_6_anchors.onnx"
       doc="ONNX model, absolute or package://PKG/PATH (overrides the file's 'model'); empty: the file's, which must then be absolute or package://"/>
  <arg name="ns" default="/" doc="namespace of the topics"/>
  <arg name="manager" default="" doc="existing nodelet manager to load into; empty: start one"/>
  <arg name="odom_frame" default="odom"
       doc="REP-105: tf is world -> odom, from the robot's own odom -> base; empty for a robot without odometry (tf world -> base)"/>
  <arg name="ranges_topic" default="uwb/ranges" doc="the UWB driver's UwbRanges topic"/>
  <arg name="adapter_config" default=""
       doc="YAML of the driver adapter's parameters (doc/on-a-robot.md): starts driver_adapter, which turns the driver's own messages into UwbRanges on ranges_topic; empty: the driver publishes UwbRanges"/>
  <arg name="motion_model" default=""
       doc="constant_velocity | odometry (the robot's wheel odometry drives the filter); empty: the file's (default constant_velocity)"/>
  <arg name="odom_topic" default="odom" doc="with motion_model odometry: the robot's nav_msgs/Odometry"/>
  <arg name="nodelet_name" default="novelty_ekf"/>
  <arg name="opencv_threads" default="-1"
       doc="OpenCV's thread pool, process-wide (the whole manager): -1 leaves it alone; 1 is fastest for this network"/>
  <arg name="manager_name" value="$(eval manager if manager != '' else 'uwb_nodelet_manager')"/>

  <group ns="$(arg ns)">
    <node if="$(eval manager == '')" pkg="nodelet" type="nodelet" name="uwb_nodelet_manager" args="manager"
          output="screen"/>
    <node pkg="nodelet" type="nodelet" name="$(arg nodelet_name)" output="screen"
          args="load uwb_novelty_ekf/NoveltyEkfNodelet $(arg manager_name)">
      <rosparam command="load" file="$(arg config)"/>
      <param if="$(eval model != '')" name="model" value="$(arg model)"/>
      <param name="odom_frame" value="$(arg odom_frame)"/>
      <param name="opencv_threads" value="$(arg opencv_threads)"/>
      <param if="$(eval motion_model != '')" name="motion_model" value="$(arg motion_model)"/>
      <remap from="uwb/ranges" to="$(arg ranges_topic)"/>
      <remap from="odom" to="$(arg odom_topic)"/>
    </node>
    <node if="$(eval adapter_config != '')" pkg="uwb_novelty_ekf" type="driver_adapter"
          name="$(arg nodelet_name)_driver_adapter" output="screen">
      <rosparam command="load" file="$(arg adapter_config)"/>
      <remap from="uwb/ranges" to="$(arg ranges_topic)"/>
    </node>
  </group>
</launch>
