# Drift set, run 1: run 0 with A3's ranges 0.4 m longer from 90 s on (a changed antenna
# delay: a new cable, a firmware update).
name: drift_offset_a3
lab: ../lab.yaml
nlos_level: none
trajectory: {type: random, duration: 180.0, speed: 0.7, waypoint_seed: 931}
obstacles: []
anchor_changes:
  - {anchor: A3, at: 90.0, offset: 0.4}
seed: 231
