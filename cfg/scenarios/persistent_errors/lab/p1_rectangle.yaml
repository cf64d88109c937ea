# Persistent errors, lab 1: the rectangle at 0.7 m/s, line of sight.
name: pe_lab_1
lab: site.yaml
nlos_level: low
trajectory: {type: rectangle, duration: 60.0, speed: 0.7}
obstacles: []
seed: 331
