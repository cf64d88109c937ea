# Campus 3: the ring road at 7 m/s, clockwise (the corners at 4 m/s: the lateral
# acceleration limit).
name: campus_3
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[15, 15], [15, 285], [285, 285], [285, 15]], duration: 150.0, speed: 7.0}
obstacles: []
seed: 463
