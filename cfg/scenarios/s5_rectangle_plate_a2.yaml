# Paper scenario 5: rectangle trajectory; a metal plate is put in front of anchor A2
# during the run (15 s to 40 s).
name: scenario_5
lab: lab.yaml
nlos_level: medium
trajectory: {type: rectangle, duration: 50.0, speed: 0.7}
obstacles:
  - {name: plate, material: metal, shape: plate, in_front_of: A2, distance: 0.35, width: 1.0, height: 2.4, active: [15.0, 40.0]}
seed: 105
