# Configuration of the C++ tests and the benchmark: the paper's lab, ~6 m x 3 m inside
# 6 anchors in a hexagon (see doc/interfaces.md for the schema).
world_frame: map
base_frame: base_link
tag_height: 0.30
anchors:
  - {id: "A0", position: [0.0, 0.0, 1.5]}
  - {id: "A1", position: [3.0, -1.0, 2.0]}
  - {id: "A2", position: [6.0, 0.0, 1.6]}
  - {id: "A3", position: [6.0, 3.0, 1.5]}
  - {id: "A4", position: [3.0, 4.0, 2.1]}
  - {id: "A5", position: [0.0, 3.0, 1.7]}
model: test_autoencoder.onnx
mode: novelty_full
# The core tests were written against the paper's filter; tests of the robust defaults,
# the calibration and the smoothing set those keys themselves.
paper_defaults: true
