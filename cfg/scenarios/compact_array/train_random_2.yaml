# Nominal training run 2 of the compact array: random waypoints over the area, no obstacle.
name: compact_train_random_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 150.0, speed: 1.5, waypoint_seed: 972}
obstacles: []
seed: 272
