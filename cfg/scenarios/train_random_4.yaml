# Nominal training run 4: random trajectory over the whole area, no obstacle.
name: train_random_4
lab: lab.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 904}
obstacles: []
seed: 204
