# Campus 1: the west loop (three blocks) at 3 m/s.
name: campus_1
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[15, 15], [105, 15], [105, 285], [15, 285]], duration: 180.0, speed: 3.0}
obstacles: []
seed: 461
