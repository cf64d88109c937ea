# Nominal training run 5: random trajectory over the whole area, no obstacle.
name: train_random_5
lab: lab.yaml
nlos_level: none
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 905}
obstacles: []
seed: 205
