%YAML 1.0
---
# Test fixture: a 4-input network (copy of models/lab_4_anchors.onnx) whose sidecar lists
# the 6 anchors of the lab: the model's input size does not match the anchors.
format_version: 1
anchor_ids: [A0, A1, A2, A3, A4, A5]
normalization:
  range_min: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  range_max: [8.0, 8.0, 8.0, 8.0, 8.0, 8.0]
