# Nominal training run 1: random trajectory over the whole area, no obstacle.
name: train_random_1
lab: lab.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 901}
obstacles: []
seed: 201
