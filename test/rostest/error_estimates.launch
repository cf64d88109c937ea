<!-- Two filters on one bag (the checker plays it: check_error_estimates.py): /errors with
     range error states (range_error_sigma 0.05 m, range_error_time_constant 10 s), /plain
     with every error key at its default 0. `kind` is nodelet (one manager) or node. The
     bag has no odometry: odom_frame "" (tf world -> base directly). -->
<launch>
  <arg name="kind" default="nodelet"/>
  <arg name="config" default="$(find uwb_novelty_ekf)/models/lab_6_anchors_config.yaml"/>
  <arg name="model" default="$(find uwb_novelty_ekf)/models/lab_6_anchors.onnx"/>

  <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="manager" args="manager" output="screen"/>
  <group ns="errors">
    <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="novelty_ekf" output="screen"
          args="load uwb_novelty_ekf/NoveltyEkfNodelet /manager">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="range_error_sigma" value="0.05"/>
      <param name="range_error_time_constant" value="10.0"/>
      <param name="diagnostic_period" value="0.5"/>
      <param name="base_frame" value="errors/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
    <node if="$(eval kind == 'node')" pkg="uwb_novelty_ekf" type="novelty_ekf_node" name="novelty_ekf" output="screen">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="range_error_sigma" value="0.05"/>
      <param name="range_error_time_constant" value="10.0"/>
      <param name="diagnostic_period" value="0.5"/>
      <param name="base_frame" value="errors/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
  </group>
  <group ns="plain">
    <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="novelty_ekf" output="screen"
          args="load uwb_novelty_ekf/NoveltyEkfNodelet /manager">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="diagnostic_period" value="0.5"/>
      <param name="base_frame" value="plain/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
    <node if="$(eval kind == 'node')" pkg="uwb_novelty_ekf" type="novelty_ekf_node" name="novelty_ekf" output="screen">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="diagnostic_period" value="0.5"/>
      <param name="base_frame" value="plain/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
  </group>
</launch>
