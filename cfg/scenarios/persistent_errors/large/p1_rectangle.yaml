# Persistent errors, 60 m site 1: the rectangle at 3 m/s, line of sight.
name: pe_large_1
lab: site.yaml
nlos_level: low
trajectory: {type: rectangle, duration: 90.0, speed: 3.0}
obstacles: []
seed: 341
