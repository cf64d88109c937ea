# Persistent errors, 60 m site: nominal training run 1, random waypoints over the area, no obstacle.
name: pe_large_train_random_1
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 90.0, speed: 2.5, waypoint_seed: 941}
obstacles: []
seed: 241
