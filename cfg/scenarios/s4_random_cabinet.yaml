# Paper scenario 4: random trajectory with a metal cabinet at the top-left side of the
# area: NLoS only from the positions whose line of sight to an anchor passes behind it.
name: scenario_4
lab: lab.yaml
nlos_level: high
trajectory: {type: random, duration: 80.0, speed: 0.7, waypoint_seed: 404}
obstacles:
  - {name: cabinet, material: metal, shape: box, center: [0.55, 3.05], size: [1.1, 0.45], height: 2.2}
seed: 104
