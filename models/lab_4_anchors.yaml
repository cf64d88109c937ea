%YAML 1.0
---
format_version: 1
anchor_ids: [A0, A2, A3, A5]
normalization:
  range_min: [1.8079525605968492, 1.9238568509838778, 2.563987332496886, 2.2516808891658555]
  range_max: [6.979859384455806, 7.017042413147408, 7.413756198975015, 7.176875467501938]
training:
  bags: [train_random_1_4anchors.bag, train_random_2_4anchors.bag, train_random_3_4anchors.bag,
    train_random_4_4anchors.bag, train_random_5_4anchors.bag]
  samples: 2979
  training_samples: 2383
  validation_samples: 596
  architecture: [4, 15, 30, 15, 4]
  epochs: 30
  batch: 32
  lr: 0.001
  seed: 0
  normalization: per-anchor
  final_training_mse: 0.00016118765736486884
  final_validation_mse: 0.0001750422961777076
  opencv_max_abs_diff: 2.384185791015625e-07
  torch_version: "1.13.0a0"
score_percentiles:
  p50: 0.004490405321121216
  p90: 0.011913090944290161
  p95: 0.015318676829338074
  p99: 0.02964380681514741
  mean: 0.006235428154468536
  per_anchor_p95: [0.019360029697418214, 0.013358618319034576, 0.011573219299316399,
    0.014093576371669766]
bias_fit:
  m: 5.195388398626269
  q: 0.13694867857020307
  per_anchor:
    - {m: 5.605785902563723, q: 0.10645782134297818}
    - {m: 3.0735407288094807, q: 0.14090241672223877}
    - {m: 3.782594956405442, q: 0.17752783694051827}
    - {m: 8.31963200672643, q: 0.12290663927507708}
