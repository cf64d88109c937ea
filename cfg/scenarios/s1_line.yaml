# Paper scenario 1: line trajectory, nominal room (low NLoS).
name: scenario_1
lab: lab.yaml
nlos_level: low
trajectory: {type: line, duration: 50.0, speed: 0.7}
obstacles: []
seed: 101
