# A large outdoor site: 60 m x 60 m inside four ranging beacons at its corners, a vehicle
# at 1-4 m/s with wheel odometry. Made to stress what a 7 m lab cannot: ranges whose error
# grows with the distance (per-anchor scale errors of 3-8 %, as a firmware's wrong speed
# of light, a fast clock or a long antenna cable give, plus constant offsets), 0.5 m range
# noise, distances up to 90 m, and a vehicle twenty times faster than it is wide. Read by
# src/uwb_novelty_ekf/simulator.py (the range model's terms are explained there);
# `scale` is the anchor's range scale error: range = (1 + scale) x distance + bias + ...
name: large_site_sim
world_frame: map
tag_height: 1.20               # m, tag on the vehicle's roof
walls: []                      # outdoors: no walls, only the ground reflects
wall_reflection: 0.0
floor_reflection: 0.30
area: [0.0, 0.0, 60.0, 60.0]
robot: {max_speed: 4.0, max_accel: 1.5, max_lateral_accel: 1.5}
anchors:
  - {id: "B0", position: [-4.0, -4.0, 2.5], bias: 0.30, scale: 0.07}
  - {id: "B1", position: [64.0, -4.0, 3.2], bias: -0.20, scale: 0.03}
  - {id: "B2", position: [64.0, 64.0, 2.0], bias: 0.50, scale: 0.08}
  - {id: "B3", position: [-4.0, 64.0, 2.8], bias: 0.10, scale: 0.05}
anchor_sets:
  4: ["B0", "B1", "B2", "B3"]
range_model:
  rate: 5.0                    # Hz, ranging epochs (every beacon each epoch)
  los_sigma: 0.50              # m, white range noise
  pulse_width: 0.30            # m
  outlier_rate: 0.003          # per range
  outlier_range: [2.0, 20.0]   # m, added by a gross outlier
  ground_truth_rate: 50.0      # Hz
materials:
  metal:    {excess: metal, eps_r: 1.0, sigma: 1.0, tail_mean: 2.0, tail_prob: 0.50, missing: 0.10}
  concrete: {excess: dielectric, eps_r: 6.0, sigma: 0.8, tail_mean: 1.0, tail_prob: 0.30, missing: 0.05}
# A vehicle's wheel odometry: larger systematic errors than a lab robot's (tyres, not
# calibrated wheels), values per the same model as lab.yaml's. vehicle_seed: the
# systematic errors are this vehicle's, the same in every run (only noise and slip vary).
odometry:
  vehicle_seed: 77
  rate: 50.0
  wheelbase: 1.20
  wheel_radius_sigma: 0.01
  wheel_ratio_sigma: 0.002
  wheelbase_sigma: 0.01
  wheel_noise: 0.01
  slip_rate: 0.05
  slip_duration: [0.3, 1.0]
  slip_loss: [0.02, 0.08]
