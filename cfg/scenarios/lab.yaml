# The simulated lab: a stand-in for the paper's PIC4SeR room (about 6 m x 3 m inside 6
# UWB anchors in a hexagon, Clearpath Jackal, Vicon ground truth). Read by
# src/uwb_novelty_ekf/simulator.py; every number of the range model is explained there.
name: pic4ser_lab_sim
world_frame: map
tag_height: 0.30               # m, tag on the robot
# Room walls (polygon, m): reflecting surfaces for the multipath term.
walls: [[-1.2, -1.4], [7.2, -1.4], [7.2, 4.4], [-1.2, 4.4]]
wall_reflection: 0.45          # amplitude of a wall's contribution (plasterboard/concrete)
floor_reflection: 0.35         # the floor (the tag is only 0.3 m above it)
# The rectangle the robot drives in (x_min, y_min, x_max, y_max).
area: [0.3, 0.3, 5.7, 2.7]
robot: {max_speed: 1.0, max_accel: 1.0, max_lateral_accel: 0.7}
# Anchors in a hexagon around the area, at different heights as mounted on walls and
# stands. `bias`: per-anchor constant range offset (antenna delay calibration residual).
anchors:
  - {id: "A0", position: [-0.45, -0.45, 1.45], bias: 0.09}
  - {id: "A1", position: [3.00, -0.95, 2.10], bias: 0.12}
  - {id: "A2", position: [6.45, -0.45, 1.60], bias: 0.10}
  - {id: "A3", position: [6.45, 3.45, 2.35], bias: 0.13}
  - {id: "A4", position: [3.00, 3.95, 1.75], bias: 0.08}
  - {id: "A5", position: [-0.45, 3.45, 1.90], bias: 0.11}
# The ablation's layouts: the side anchors (A1, A4: middle of the long sides) removed.
anchor_sets:
  6: ["A0", "A1", "A2", "A3", "A4", "A5"]
  5: ["A0", "A1", "A2", "A3", "A5"]
  4: ["A0", "A2", "A3", "A5"]
range_model:
  rate: 10.0                   # Hz, ranging epochs
  los_sigma: 0.035             # m, white range noise in line of sight
  pulse_width: 0.30            # m (1 ns): reflections with a smaller excess path bias the first path
  outlier_rate: 0.003          # per range, gross first-path detection errors
  outlier_range: [0.8, 6.0]    # m, added to the range by a gross outlier
  ground_truth_rate: 100.0     # Hz
  # Optional, absent in the paper's lab: each anchor's slowly varying range error over the
  # tag's place (multipath and antenna patterns), a Gaussian process drawn per site and
  # anchor (uwb_novelty_ekf/error_field.py), e.g.
  # error_field: {sigma: 0.1, length_scale: 2.0, seed: 1}   # m, m; scaled with the site
materials:
  # excess: how the first path is delayed. "dielectric": (sqrt(eps_r) - 1) * thickness
  # crossed; "metal": no penetration, the first path diffracts around the obstacle.
  metal:    {excess: metal, eps_r: 1.0, sigma: 0.12, tail_mean: 0.30, tail_prob: 0.50, missing: 0.10}
  wood:     {excess: dielectric, eps_r: 2.0, sigma: 0.06, tail_mean: 0.05, tail_prob: 0.15, missing: 0.01}
  concrete: {excess: dielectric, eps_r: 6.0, sigma: 0.10, tail_mean: 0.10, tail_prob: 0.30, missing: 0.05}
# Wheel odometry of the differential-drive robot (simulate --odometry writes /odom and
# /tf odom -> base_link). The dominant errors of wheel odometry are systematic (Borenstein
# and Feng, "Measurement and correction of systematic odometry errors in mobile robots",
# IEEE Trans. Robotics and Automation 1996, UMBmark): unequal wheel diameters (a heading
# drift proportional to distance) and an uncertain effective wheelbase (a heading error
# proportional to the angle turned), both drawn once per run; a common wheel-radius error
# scales every distance; plus random wheel noise (variance proportional to the travel)
# and slip episodes in which one wheel loses part of its travel (a turn the odometry does
# not see). Values of a calibrated differential drive on a lab floor (UMBmark's corrected
# robots: wheel-diameter and wheelbase errors of 0.1-0.5 %): degrees of heading and
# percent of the distance over a 50 s run.
odometry:
  rate: 50.0                   # Hz, nav_msgs/Odometry messages
  wheelbase: 0.37              # m, what the driver integrates with
  wheel_radius_sigma: 0.005    # common wheel-radius error, 1 sigma (distance scale)
  wheel_ratio_sigma: 0.001     # right/left diameter difference, 1 sigma (heading drift)
  wheelbase_sigma: 0.005       # effective wheelbase error, 1 sigma (heading scale in turns)
  wheel_noise: 0.005           # m per sqrt(m) of a wheel's travel, 1 sigma
  slip_rate: 0.02              # slip episodes per second
  slip_duration: [0.3, 1.0]    # s, uniform
  slip_loss: [0.02, 0.08]      # fraction of one wheel's travel lost, uniform
  # Optional, absent in the paper's lab: a heading drift drawn per run (a yaw-rate bias, as a
  # gyro-aided base or a drifting IMU gives; always the run's, also with vehicle_seed), e.g.
  # heading_drift_sigma: 0.1   # deg/s, 1 sigma; each run's true errors: RUN.truth.yaml beside its bag
