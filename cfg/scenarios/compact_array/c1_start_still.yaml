# Compact array 1: the robot stands still for 13 s, then drives random waypoints at 1.5 m/s.
name: compact_1
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 120.0, speed: 1.5, waypoint_seed: 981, start_pause: 13.0}
obstacles: []
seed: 311
