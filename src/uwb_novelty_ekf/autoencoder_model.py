"""The novelty autoencoder of the paper and its export to ONNX plus sidecar YAML.

The network is fully connected N -> E1 -> E2 -> D1 -> N (paper: 15/30/15), ReLU after
every layer but the last, LeakyReLU after the last. Inputs are ranges normalised per
anchor to [0, 1] with the sidecar's range_min / range_max; the C++ runner
(include/uwb_novelty_ekf/novelty/autoencoder.h) reads the same sidecar.
"""
import numpy as np
import torch
from torch import nn

SIDECAR_FORMAT_VERSION = 2  # 2: a `calibration` mapping (site calibration); 1 still loads
ONNX_OPSET = 11


class NoveltyAutoencoder(nn.Module):
    def __init__(self, n_inputs, e1=15, e2=30, d1=15):
        super().__init__()
        self.n_inputs = n_inputs
        self.layers = nn.Sequential(
            nn.Linear(n_inputs, e1), nn.ReLU(),
            nn.Linear(e1, e2), nn.ReLU(),
            nn.Linear(e2, d1), nn.ReLU(),
            nn.Linear(d1, n_inputs), nn.LeakyReLU(),
        )

    def forward(self, x):
        return self.layers(x)


def normalise(ranges, range_min, range_max):
    """(r - min) / (max - min), per anchor; arrays broadcast over rows."""
    return (np.asarray(ranges, dtype=np.float64) - range_min) / (range_max - range_min)


def export_onnx(model, path):
    """ONNX opset 11 with a dynamic batch axis: what OpenCV 4.6 dnn loads."""
    model.eval()
    dummy = torch.full((1, model.n_inputs), 0.5, dtype=torch.float32)
    torch.onnx.export(model, dummy, path, opset_version=ONNX_OPSET, input_names=["ranges"],
                      output_names=["reconstruction"],
                      dynamic_axes={"ranges": {0: "batch"}, "reconstruction": {0: "batch"}})


def write_yaml(path, doc):
    """Plain YAML (PyYAML's safe dump, keys in the given order): what the C++ side reads
    with yaml-cpp."""
    import yaml

    with open(path, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=False, default_flow_style=None)


def write_sidecar(path, anchor_ids, range_min, range_max, extra=None):
    """The sidecar YAML next to MODEL.onnx (read by the C++ Autoencoder::load)."""
    doc = {
        "format_version": SIDECAR_FORMAT_VERSION,
        "anchor_ids": [str(a) for a in anchor_ids],
        "normalization": {
            "range_min": [float(v) for v in np.broadcast_to(range_min, (len(anchor_ids),))],
            "range_max": [float(v) for v in np.broadcast_to(range_max, (len(anchor_ids),))],
        },
    }
    if extra:
        doc.update(extra)
    write_yaml(path, doc)
