<!-- Demo: plays the bundled scenario-5 bag (a metal plate in front of anchor A2 from
     15 s to 40 s) into the nodelet and shows the estimate, its covariance, the trail and
     the anchors coloured by novelty in rviz. -->
<launch>
  <arg name="bag" default="$(find uwb_novelty_ekf)/test/data/scenario_5_6anchors.bag"/>
  <arg name="rate" default="1.0"/>
  <arg name="rviz" default="true"/>
  <arg name="play_args" default="--loop" doc="rosbag play's options, e.g. '-u 19.25' to stop 19.25 s in"/>

  <!-- The bag has no odometry: tf map -> base_link directly (a robot without odometry). -->
  <include file="$(find uwb_novelty_ekf)/launch_files/novelty_ekf_nodelet.launch">
    <arg name="odom_frame" value=""/>
  </include>
  <node pkg="rosbag" type="play" name="player" args="$(arg play_args) --rate $(arg rate) $(arg bag)"/>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz"
        args="-d $(find uwb_novelty_ekf)/launch_files/rviz/novelty_ekf.rviz"/>
</launch>
