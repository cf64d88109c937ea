# Paper scenario 8: infinite trajectory; the plate of scenario 7 in front of A5 (15-40 s).
name: scenario_8
lab: lab.yaml
nlos_level: medium
trajectory: {type: infinite, duration: 50.0, speed: 0.7}
obstacles:
  - {name: plate, material: metal, shape: plate, in_front_of: A5, distance: 0.35, width: 1.0, height: 2.4, active: [15.0, 40.0]}
seed: 108
