# Paper scenario 2: rectangle trajectory, nominal room (low NLoS).
name: scenario_2
lab: lab.yaml
nlos_level: low
trajectory: {type: rectangle, duration: 50.0, speed: 0.7}
obstacles: []
seed: 102
