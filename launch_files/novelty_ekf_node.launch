<!-- The Nov-EKF as a standalone node (same code as the nodelet). -->
<launch>
  <arg name="config" default="$(find uwb_novelty_ekf)/models/lab_6_anchors_config.yaml"/>
  <arg name="model" default="$(find uwb_novelty_ekf)/models/lab_6_anchors.onnx"/>
  <arg name="ns" default="/"/>
  <arg name="odom_frame" default="odom"
       doc="REP-105: tf is world -> odom, from the robot's own odom -> base; empty for a robot without odometry (tf world -> base)"/>
  <arg name="ranges_topic" default="uwb/ranges"/>
  <arg name="adapter_config" default=""
       doc="YAML of the driver adapter's parameters (doc/on-a-robot.md): starts driver_adapter, which turns the driver's own messages into UwbRanges on ranges_topic; empty: the driver publishes UwbRanges"/>
  <arg name="motion_model" default=""
       doc="constant_velocity | odometry (the robot's wheel odometry drives the filter); empty: the file's (default constant_velocity)"/>
  <arg name="odom_topic" default="odom" doc="with motion_model odometry: the robot's nav_msgs/Odometry"/>
  <arg name="node_name" default="novelty_ekf"/>
  <arg name="opencv_threads" default="1"
       doc="OpenCV's thread pool: the process is this node's own, and one thread is fastest for one small network per message; -1 leaves OpenCV alone"/>

  <group ns="$(arg ns)">
    <node pkg="uwb_novelty_ekf" type="novelty_ekf_node" name="$(arg node_name)" output="screen">
      <rosparam command="load" file="$(arg config)"/>
      <param if="$(eval model != '')" name="model" value="$(arg model)"/>
      <param name="odom_frame" value="$(arg odom_frame)"/>
      <param name="opencv_threads" value="$(arg opencv_threads)"/>
      <param if="$(eval motion_model != '')" name="motion_model" value="$(arg motion_model)"/>
      <remap from="uwb/ranges" to="$(arg ranges_topic)"/>
      <remap from="odom" to="$(arg odom_topic)"/>
    </node>
    <node if="$(eval adapter_config != '')" pkg="uwb_novelty_ekf" type="driver_adapter"
          name="$(arg node_name)_driver_adapter" output="screen">
      <rosparam command="load" file="$(arg adapter_config)"/>
      <remap from="uwb/ranges" to="$(arg ranges_topic)"/>
    </node>
  </group>
</launch>
