# Large site 2: a figure-8 at 2 m/s; a parked container (metal) blocks B1 from 40 s to 90 s.
name: large_2
lab: site.yaml
nlos_level: medium
trajectory: {type: infinite, duration: 150.0, speed: 2.0}
obstacles:
  - {name: container, material: metal, shape: plate, in_front_of: B1, distance: 3.0, width: 6.0, height: 2.6, active: [40.0, 90.0]}
seed: 302
