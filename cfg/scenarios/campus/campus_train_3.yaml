# Nominal training run 3 of the campus: the two east-west inner roads at 5 m/s.
name: campus_train_3
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[15, 105], [285, 105], [285, 195], [15, 195]], duration: 160.0, speed: 5.0}
obstacles: []
seed: 453
