# The paper's own numbers (Albertin et al., Tables 1 and 2; ../shared/docs/paper-notes.md),
# which `evaluate` puts in columns beside ours. Its ablation is a figure without numbers.
table1_average_novelty_score:   # per scenario
  1: 0.018
  2: 0.017
  3: 0.019
  4: 0.032
  5: 0.025
  6: 0.028
  7: 0.026
  8: 0.023
  9: 0.042
table2_cm:                      # 6 anchors: EKF and Nov-EKF RMSE_tot and MAE_tot
  training: {ekf_rmse_tot: 45.8, nov_rmse_tot: 12.6, ekf_mae_tot: 41.6, nov_mae_tot: 11.0}
  1: {ekf_rmse_tot: 36.6, nov_rmse_tot: 13.3, ekf_mae_tot: 32.7, nov_mae_tot: 11.4}
  2: {ekf_rmse_tot: 49.0, nov_rmse_tot: 23.1, ekf_mae_tot: 42.8, nov_mae_tot: 19.9}
  3: {ekf_rmse_tot: 44.1, nov_rmse_tot: 13.2, ekf_mae_tot: 39.7, nov_mae_tot: 12.2}
  4: {ekf_rmse_tot: 46.1, nov_rmse_tot: 18.0, ekf_mae_tot: 41.2, nov_mae_tot: 14.8}
  5: {ekf_rmse_tot: 48.5, nov_rmse_tot: 22.0, ekf_mae_tot: 41.8, nov_mae_tot: 18.9}
  6: {ekf_rmse_tot: 45.3, nov_rmse_tot: 13.8, ekf_mae_tot: 39.7, nov_mae_tot: 12.4}
  7: {ekf_rmse_tot: 52.0, nov_rmse_tot: 27.2, ekf_mae_tot: 44.6, nov_mae_tot: 23.3}
  8: {ekf_rmse_tot: 63.9, nov_rmse_tot: 23.0, ekf_mae_tot: 51.4, nov_mae_tot: 18.7}
  9: {ekf_rmse_tot: 54.7, nov_rmse_tot: 24.3, ekf_mae_tot: 48.0, nov_mae_tot: 22.5}
  average (test): {ekf_rmse_tot: 48.9, nov_rmse_tot: 19.8, ekf_mae_tot: 42.5, nov_mae_tot: 17.1}
ablation: >-
  the paper (a figure, no numbers): with 4, 5 and 6 anchors, static EKF > Nov-EKF with
  covariance only > Nov-EKF with covariance and bias in every scenario
