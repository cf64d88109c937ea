# Persistent errors, 60 m site 2: the figure-8 at 2 m/s; a parked container (metal) blocks B1 from 30 s to 60 s.
name: pe_large_2
lab: site.yaml
nlos_level: medium
trajectory: {type: infinite, duration: 90.0, speed: 2.0}
obstacles:
  - {name: container, material: metal, shape: plate, in_front_of: B1, distance: 3.0, width: 6.0, height: 2.6, active: [30.0, 60.0]}
seed: 342
