# Compact array 2: another start, still for 13 s, then random waypoints at 1 m/s.
name: compact_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 120.0, speed: 1.0, waypoint_seed: 982, start_pause: 13.0}
obstacles: []
seed: 312
