# Paper scenario 9: infinite trajectory; a fixed obstacle (a concrete pillar) in front
# of A3 for the whole run, plus a metal plate placed in front of A0 during the run.
name: scenario_9
lab: lab.yaml
nlos_level: high
trajectory: {type: infinite, duration: 50.0, speed: 0.7}
obstacles:
  - {name: pillar, material: concrete, shape: plate, in_front_of: A3, distance: 0.5, width: 0.9, height: 2.8, thickness: 0.3}
  - {name: plate, material: metal, shape: plate, in_front_of: A0, distance: 0.35, width: 1.0, height: 2.4, active: [15.0, 40.0]}
seed: 109
