# Nominal training run 1 of the large site: random waypoints over the whole area, no obstacle.
name: large_train_random_1
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 120.0, speed: 2.5, waypoint_seed: 951}
obstacles: []
seed: 251
