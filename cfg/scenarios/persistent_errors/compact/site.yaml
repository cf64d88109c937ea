# Persistent errors (issue 30), compact array: cfg/scenarios/compact_array (four beacons on
# two masts 2 m apart, the robot 3-40 m away, outside their hull) with an error field per
# anchor: 0.05 m sd (the issue's low end, half the range noise: seen from outside the
# array, an error that differs between anchors 0.3 m apart in plan turns the bearing, and
# 0.1 m made the odometry filter diverge in one run) and a 4 m length scale (3-5 s at its
# speeds). Its odometry stays the array's (the vehicle's small errors, vehicle_seed). Each
# run's true errors: RUN.truth.yaml beside its bag (simulator.load_site: `base`).
base: ../../compact_array/site.yaml
name: pe_compact_sim
range_model:
  error_field: {sigma: 0.05, length_scale: 4.0, seed: 303}   # m, m
