# Nominal training run 1 of the compact array: random waypoints over the area, no obstacle.
name: compact_train_random_1
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 150.0, speed: 1.5, waypoint_seed: 971}
obstacles: []
seed: 271
