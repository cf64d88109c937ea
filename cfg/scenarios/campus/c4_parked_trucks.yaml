# Campus 4: the north-east loop at 2 m/s past parked vehicles: two lorries (metal boxes)
# on the road sides by C9 and C13, and a container by C10 for 60 s: extra NLoS on top of
# the buildings'.
name: campus_4
lab: site.yaml
nlos_level: high
trajectory: {type: route, waypoints: [[105, 105], [285, 105], [285, 285], [105, 285]], duration: 180.0, speed: 2.0}
obstacles:
  - {name: lorry_c9, material: metal, shape: box, center: [272.0, 135.0], size: [2.5, 12.0], height: 3.8}
  - {name: lorry_c13, material: metal, shape: box, center: [225.0, 276.0], size: [12.0, 2.5], height: 3.8}
  - {name: container_c10, material: metal, shape: box, center: [208.0, 180.0], size: [2.5, 12.0], height: 2.6, active: [40.0, 100.0]}
seed: 464
