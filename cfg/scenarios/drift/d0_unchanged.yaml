# Drift set, run 0: three minutes of random driving over the whole lab, no obstacle and
# nothing changed: the reference for the drift monitor's false alarms and the RMSE the
# site had before the change of runs 1 and 2 (the same trajectory and noise).
name: drift_unchanged
lab: ../lab.yaml
nlos_level: none
trajectory: {type: random, duration: 180.0, speed: 0.7, waypoint_seed: 931}
obstacles: []
seed: 231
