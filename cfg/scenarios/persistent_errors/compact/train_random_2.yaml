# Persistent errors, compact array: nominal training run 2, random waypoints over the area, no obstacle.
name: pe_compact_train_random_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 100.0, speed: 1.5, waypoint_seed: 952}
obstacles: []
seed: 252
