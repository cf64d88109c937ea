# Nominal training run 2 of the large site: random waypoints over the whole area, no obstacle.
name: large_train_random_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 120.0, speed: 2.5, waypoint_seed: 952}
obstacles: []
seed: 252
