# Persistent errors, lab 3: random waypoints at 0.7 m/s with the metal cabinet of scenario 4.
name: pe_lab_3
lab: site.yaml
nlos_level: high
trajectory: {type: random, duration: 60.0, speed: 0.7, waypoint_seed: 934}
obstacles:
  - {name: cabinet, material: metal, shape: box, center: [0.55, 3.05], size: [1.1, 0.45], height: 2.2}
seed: 333
