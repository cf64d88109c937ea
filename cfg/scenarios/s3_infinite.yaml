# Paper scenario 3: infinite (figure-8) trajectory, nominal room (low NLoS).
name: scenario_3
lab: lab.yaml
nlos_level: low
trajectory: {type: infinite, duration: 50.0, speed: 0.7}
obstacles: []
seed: 103
