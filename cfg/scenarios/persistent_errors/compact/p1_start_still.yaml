# Persistent errors, compact array 1: standing still for 13 s, then random waypoints at 1.5 m/s.
name: pe_compact_1
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 90.0, speed: 1.5, waypoint_seed: 983, start_pause: 13.0}
obstacles: []
seed: 351
