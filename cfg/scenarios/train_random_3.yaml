# Nominal training run 3: random trajectory over the whole area, no obstacle.
name: train_random_3
lab: lab.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 903}
obstacles: []
seed: 203
