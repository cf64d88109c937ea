# Drift set, run 2: run 0 with A3's antenna 0.5 m from its surveyed position from 90 s on
# (re-mounted, knocked): 0.4 m along x, 0.3 m along y, away from the lab (its ranges longer).
name: drift_moved_a3
lab: ../lab.yaml
nlos_level: none
trajectory: {type: random, duration: 180.0, speed: 0.7, waypoint_seed: 931}
obstacles: []
anchor_changes:
  - {anchor: A3, at: 90.0, move: [0.4, 0.3, 0.0]}
seed: 231
