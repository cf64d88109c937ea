# Large site 1: a rectangle at 3 m/s, line of sight.
name: large_1
lab: site.yaml
nlos_level: low
trajectory: {type: rectangle, duration: 150.0, speed: 3.0}
obstacles: []
seed: 301
