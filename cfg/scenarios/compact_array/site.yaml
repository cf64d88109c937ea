# A compact anchor array: four ranging beacons on two masts 2 m apart (at 0.5 m and 2 m
# on each, the upper ones 0.3 m off the mast line), the robot 3-40 m away, outside their
# hull. In plan the anchors are nearly on one line: the mirror image of the robot across
# it has nearly the same ranges (0.3 m of plan width against 0.1 m of range noise), the
# geometry of a real outdoor run whose first fix was the mirror, 12 m off, published as
# certain. Made to check that the initialisation knows when it is ambiguous. Read by
# src/uwb_novelty_ekf/simulator.py.
name: compact_array_sim
world_frame: map
tag_height: 0.50
walls: []
wall_reflection: 0.0
floor_reflection: 0.30
area: [3.0, -20.0, 40.0, 20.0]
robot: {max_speed: 1.5, max_accel: 1.0, max_lateral_accel: 1.0}
anchors:
  - {id: "C0", position: [0.0, 0.0, 0.5], bias: 0.10, scale: 0.01}
  - {id: "C1", position: [0.0, 0.3, 2.0], bias: 0.15, scale: 0.01}
  - {id: "C2", position: [2.0, 0.0, 0.5], bias: 0.05, scale: 0.01}
  - {id: "C3", position: [2.0, 0.3, 2.0], bias: 0.12, scale: 0.01}
anchor_sets:
  4: ["C0", "C1", "C2", "C3"]
range_model:
  rate: 5.0
  los_sigma: 0.10
  pulse_width: 0.30
  outlier_rate: 0.003
  outlier_range: [1.0, 10.0]
  ground_truth_rate: 50.0
materials:
  metal:    {excess: metal, eps_r: 1.0, sigma: 0.3, tail_mean: 0.5, tail_prob: 0.50, missing: 0.10}
odometry:
  vehicle_seed: 78
  rate: 50.0
  wheelbase: 0.50
  wheel_radius_sigma: 0.005
  wheel_ratio_sigma: 0.001
  wheelbase_sigma: 0.005
  wheel_noise: 0.005
  slip_rate: 0.02
  slip_duration: [0.3, 1.0]
  slip_loss: [0.02, 0.08]
