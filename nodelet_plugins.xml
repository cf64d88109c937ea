<library path="lib/libuwb_novelty_ekf_nodelet">
  <class name="uwb_novelty_ekf/NoveltyEkfNodelet" type="uwb_novelty_ekf::NoveltyEkfNodelet" base_class_type="nodelet::Nodelet">
    <description>UWB localization with autoencoder novelty detection (Nov-EKF): uwb/ranges in; uwb/odometry, uwb/pose, uwb/novelty, uwb/novelty_markers, tf and diagnostics out.</description>
  </class>
</library>
