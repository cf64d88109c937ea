# Persistent errors, 60 m site 3: random waypoints at 1.5 m/s; the concrete building by B2's corner.
name: pe_large_3
lab: site.yaml
nlos_level: medium
trajectory: {type: random, duration: 90.0, speed: 1.5, waypoint_seed: 943}
obstacles:
  - {name: building, material: concrete, shape: box, center: [61.0, 61.0], size: [2.0, 2.0], height: 6.0}
seed: 343
