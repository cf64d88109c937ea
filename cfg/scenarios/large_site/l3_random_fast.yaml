# Large site 3: random waypoints at 4 m/s; a concrete building stands by the corner of B2,
# outside the driving area, and blocks B2 from much of the site.
name: large_3
lab: site.yaml
nlos_level: medium
trajectory: {type: random, duration: 150.0, speed: 4.0, waypoint_seed: 961}
obstacles:
  - {name: building, material: concrete, shape: box, center: [61.0, 61.0], size: [2.0, 2.0], height: 6.0}
seed: 303
