# Large site 4: random waypoints at 1 m/s; the building by B2 (outside the driving area)
# and a container in front of B3 from 30 s to 100 s.
name: large_4
lab: site.yaml
nlos_level: high
trajectory: {type: random, duration: 150.0, speed: 1.0, waypoint_seed: 962}
obstacles:
  - {name: building, material: concrete, shape: box, center: [61.0, 61.0], size: [2.0, 2.0], height: 6.0}
  - {name: container, material: metal, shape: plate, in_front_of: B3, distance: 3.0, width: 6.0, height: 2.6, active: [30.0, 100.0]}
seed: 304
