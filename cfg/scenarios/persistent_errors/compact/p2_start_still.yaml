# Persistent errors, compact array 2: standing still for 13 s, then random waypoints at 1 m/s.
name: pe_compact_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 90.0, speed: 1.0, waypoint_seed: 984, start_pause: 13.0}
obstacles: []
seed: 352
