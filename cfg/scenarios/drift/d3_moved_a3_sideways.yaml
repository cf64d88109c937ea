# Drift set, run 3: run 0 with A3's antenna 0.5 m from its surveyed position from 90 s on
# sideways: 0.3 m along x, -0.4 m along y, across the lines of sight to most of the lab, so its ranges change little (the hard case for the monitor; the estimate hardly suffers either).
name: drift_moved_a3_sideways
lab: ../lab.yaml
nlos_level: none
trajectory: {type: random, duration: 180.0, speed: 0.7, waypoint_seed: 931}
obstacles: []
anchor_changes:
  - {anchor: A3, at: 90.0, move: [0.3, -0.4, 0.0]}
seed: 231
