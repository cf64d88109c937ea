%YAML 1.0
---
format_version: 2
anchor_ids: [A0, A2, A3, A5]
normalization:
  range_min: [1.8079525605968492, 1.9238568509838778, 2.563987332496886, 2.2516808891658555]
  range_max: [6.979859384455806, 7.017042413147408, 7.413756198975015, 7.176875467501938]
training:
  bags: [train_random_1_4anchors.bag, train_random_2_4anchors.bag, train_random_3_4anchors.bag,
    train_random_4_4anchors.bag, train_random_5_4anchors.bag]
  samples: 2979
  training_samples: 2384
  validation_samples: 595
  architecture: [4, 20, 40, 20, 4]
  epochs: 200
  batch: 32
  lr: 0.003
  seed: 0
  normalization: per-anchor
  denoising_max_error_m: 1.0
  denoising_fraction: 0.5
  final_training_mse: 0.00046603845537096365
  final_validation_mse: 0.00016594637418165803
  opencv_max_abs_diff: 2.384185791015625e-07
  torch_version: "1.13.0a0"
score_percentiles:
  p50: 0.006798699498176575
  p90: 0.016626231372356415
  p95: 0.020232073962688446
  p99: 0.03238716274499896
  mean: 0.008439907804131508
  per_anchor_p95: [0.018996584415435783, 0.018350839614868154, 0.024819952249526975,
    0.01555040180683135]
bias_fit:
  m: 7.039428825652042
  q: 0.11438258571430578
  per_anchor:
    - {m: 8.10090987906345, q: 0.09232285366802383}
    - {m: 5.515297406771982, q: 0.12260228362980934}
    - {m: 4.749001788005063, q: 0.13229728608777383}
    - {m: 9.792506228767675, q: 0.11030791947161613}
calibration:
  source: ground_truth
  score_nominal: 0.03914213799999985
  score_saturation: 0.09353624500000098
  variance_min: 0.0014141269313594012
  variance_max: 0.14141269313594013
  static_variance: 0.0014141269313594012
  bias_slope: 0.0
  bias_offset: 0.0
  anchor_bias: [0.14703387825287173, 0.15764515538610668, 0.1944343666772439, 0.1693253933462877]
  report:
    range_sigma_per_anchor: [0.03388883374950078, 0.03576059256576107, 0.0346481920515997,
      0.03459165308988702]
    correlation_inflation_per_anchor: [1.1777841078991937, 1.0644722285963863, 1.1819654583015042,
      1.3555701730653051]
    correlation_inflation: 1.1798747831003489
    held_out_nominal_ranges: 2400
