# Persistent errors, lab 2: the figure-8 at 0.7 m/s; a metal plate in front of A2 from 20 s to 45 s.
name: pe_lab_2
lab: site.yaml
nlos_level: medium
trajectory: {type: infinite, duration: 60.0, speed: 0.7}
obstacles:
  - {name: plate, material: metal, shape: plate, in_front_of: A2, distance: 0.35, width: 1.0, height: 2.4, active: [20.0, 45.0]}
seed: 332
