<!-- Two filters on the same bag, side by side: novelty_full in /full, static in /static.
     Included by the rostests; `kind` is nodelet (one manager) or node. The bag has no
     odometry: odom_frame "" (tf world -> base directly). -->
<launch>
  <arg name="kind" default="nodelet"/>
  <arg name="rate" default="5"/>
  <arg name="config" default="$(find uwb_novelty_ekf)/models/lab_6_anchors_config.yaml"/>
  <arg name="model" default="$(find uwb_novelty_ekf)/models/lab_6_anchors.onnx"/>
  <arg name="bag" default="$(find uwb_novelty_ekf)/test/data/scenario_5_6anchors.bag"/>

  <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="manager" args="manager" output="screen"/>
  <group ns="full">
    <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="novelty_ekf" output="screen"
          args="load uwb_novelty_ekf/NoveltyEkfNodelet /manager">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="base_frame" value="full/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
    <node if="$(eval kind == 'node')" pkg="uwb_novelty_ekf" type="novelty_ekf_node" name="novelty_ekf" output="screen">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="base_frame" value="full/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
  </group>
  <group ns="static">
    <node if="$(eval kind == 'nodelet')" pkg="nodelet" type="nodelet" name="novelty_ekf" output="screen"
          args="load uwb_novelty_ekf/NoveltyEkfNodelet /manager">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="mode" value="static"/>
      <param name="base_frame" value="static/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
    <node if="$(eval kind == 'node')" pkg="uwb_novelty_ekf" type="novelty_ekf_node" name="novelty_ekf" output="screen">
      <rosparam command="load" file="$(arg config)"/>
      <param name="model" value="$(arg model)"/>
      <param name="mode" value="static"/>
      <param name="base_frame" value="static/base_link"/>
      <param name="odom_frame" value=""/>
      <remap from="uwb/ranges" to="/uwb/ranges"/>
    </node>
  </group>
  <node pkg="rosbag" type="play" name="player" args="--delay 3 --rate $(arg rate) $(arg bag)"/>
</launch>
