# Paper scenario 6: infinite trajectory; the plate of scenario 5 in front of A2 (15-40 s).
name: scenario_6
lab: lab.yaml
nlos_level: medium
trajectory: {type: infinite, duration: 50.0, speed: 0.7}
obstacles:
  - {name: plate, material: metal, shape: plate, in_front_of: A2, distance: 0.35, width: 1.0, height: 2.4, active: [15.0, 40.0]}
seed: 106
