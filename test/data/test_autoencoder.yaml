%YAML 1.0
---
format_version: 1
anchor_ids: [A0, A1, A2, A3, A4, A5]
normalization:
  range_min: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  range_max: [8.0, 8.0, 8.0, 8.0, 8.0, 8.0]
training:
  note: "test model of the C++ tests, test/generate_test_model.py"
