# Persistent errors, lab: nominal training run 2, random waypoints over the area, no obstacle.
name: pe_lab_train_random_2
lab: site.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 932}
obstacles: []
seed: 232
