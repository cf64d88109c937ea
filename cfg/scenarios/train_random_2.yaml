# Nominal training run 2: random trajectory over the whole area, no obstacle.
name: train_random_2
lab: lab.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 902}
obstacles: []
seed: 202
