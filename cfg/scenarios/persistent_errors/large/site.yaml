# Persistent errors (issue 30), 60 m: the large outdoor site (cfg/scenarios/large_site:
# four beacons, range scale errors of 3-8 % and offsets, 0.5 m noise, a vehicle at 1-4
# m/s) with an error field scaled to it (0.2 m sd, 5 m length scale: 2-4 s at its speeds)
# and the lab-sized set's odometry errors, drawn per run (vehicle_seed removed):
# distance scale 2 %, turn scale 1 %, a heading drift of 0.1 deg/s; its slip episodes. Each
# run's draws: RUN.truth.yaml beside its bag (simulator.load_site: `base`).
base: ../../large_site/site.yaml
name: pe_large_sim
range_model:
  error_field: {sigma: 0.20, length_scale: 5.0, seed: 302}   # m, m
odometry:
  vehicle_seed: null           # every run draws its own errors
  wheel_radius_sigma: 0.02
  wheel_ratio_sigma: 0.001
  wheelbase_sigma: 0.01
  heading_drift_sigma: 0.1     # deg/s
