# Persistent errors (issue 30), lab-sized: the paper's lab (cfg/scenarios/lab.yaml: its
# walls, six anchors and their offsets, range model) with errors that persist. Each
# anchor's range carries a smooth error over the tag's place (a Gaussian process, 0.1 m sd,
# 2 m length scale: about 3 s at the robot's speed), and every run is a differently
# calibrated robot: wheel-radius (distance scale) 2 %, effective wheelbase (turn scale)
# 1 %, a heading drift of 0.1 deg/s (a yaw-rate bias), all drawn per run (no
# vehicle_seed), plus the lab's diameter ratio, wheel noise and slip episodes. Each
# run's draws: RUN.truth.yaml beside its bag. Read by src/uwb_novelty_ekf/simulator.py
# (load_site: `base` is the site this one changes; a key here replaces or merges into it).
base: ../../lab.yaml
name: pe_lab_sim
range_model:
  error_field: {sigma: 0.10, length_scale: 2.0, seed: 301}   # m, m
odometry:
  wheel_radius_sigma: 0.02     # distance scale, 1 sigma, per run
  wheelbase_sigma: 0.01        # effective wheelbase (turn scale), 1 sigma, per run
  heading_drift_sigma: 0.1     # deg/s, yaw-rate bias, 1 sigma, per run
