# Nominal training run 2 of the campus: the two north-south inner roads at 3.5 m/s.
name: campus_train_2
lab: site.yaml
nlos_level: buildings
trajectory: {type: route, waypoints: [[105, 15], [195, 15], [195, 285], [105, 285]], duration: 180.0, speed: 3.5}
obstacles: []
seed: 452
