# Campus 2: a loop that winds through the campus at 5 m/s (every road but the north and
# the west part of the ring).
name: campus_2
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[15, 105], [105, 105], [105, 15], [285, 15], [285, 195], [195, 195], [195, 285], [105, 285], [105, 195], [15, 195]], duration: 180.0, speed: 5.0}
obstacles: []
seed: 462
