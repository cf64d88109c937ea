# Nominal training run 1 of the campus: the ring road at 4 m/s, anticlockwise.
name: campus_train_1
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[15, 15], [285, 15], [285, 285], [15, 285]], duration: 180.0, speed: 4.0}
obstacles: []
seed: 451
