#!/usr/bin/env python3
"""Regenerates the small committed test model of the C++ tests (test/data/):
test_autoencoder.onnx, its sidecar test_autoencoder.yaml, and reference input/output
vectors computed by PyTorch (test_autoencoder_reference.yaml), against which the C++
runner must agree to 1e-5.

The model is the paper's 6-15-30-15-6 network, trained for a few seconds on noiseless
line-of-sight ranges of the anchor layout in test/data/test_config.yaml, so that its
novelty scores mean something in the pipeline tests and the benchmark.

Usage: /usr/bin/python3 test/generate_test_model.py
"""
import os
import sys

import numpy as np
import torch
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))
from uwb_novelty_ekf.autoencoder_model import (NoveltyAutoencoder, export_onnx, normalise,  # noqa: E402
                                               write_yaml, write_sidecar)

DATA = os.path.join(HERE, "data")


def main():
    with open(os.path.join(DATA, "test_config.yaml")) as f:
        cfg = yaml.safe_load(f)
    ids = [a["id"] for a in cfg["anchors"]]
    anchors = np.array([a["position"] for a in cfg["anchors"]], dtype=np.float64)
    rng = np.random.default_rng(7)
    torch.manual_seed(7)

    n = 4000
    pos = np.column_stack([rng.uniform(0.0, 6.0, n), rng.uniform(0.0, 3.0, n), np.full(n, cfg["tag_height"])])
    ranges = np.linalg.norm(pos[:, None, :] - anchors[None, :, :], axis=2) + rng.normal(0.0, 0.02, (n, len(ids)))
    range_min, range_max = 0.0, 8.0
    x = torch.tensor(normalise(ranges, range_min, range_max), dtype=torch.float32)

    model = NoveltyAutoencoder(len(ids))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(60):
        perm = torch.randperm(n)
        for i in range(0, n, 32):
            batch = x[perm[i:i + 32]]
            opt.zero_grad()
            loss = torch.mean((model(batch) - batch) ** 2)
            loss.backward()
            opt.step()
    model.eval()

    export_onnx(model, os.path.join(DATA, "test_autoencoder.onnx"))
    write_sidecar(os.path.join(DATA, "test_autoencoder.yaml"), ids, range_min, range_max,
                  extra={"training": {"note": "test model of the C++ tests, test/generate_test_model.py"}})

    # Reference vectors: nominal ranges, and ranges with one anchor biased by +0.8 m.
    ref_in = ranges[:6].copy()
    ref_in[3:, 2] += 0.8
    with torch.no_grad():
        ref_out = model(torch.tensor(normalise(ref_in, range_min, range_max), dtype=torch.float32)).numpy()
    write_yaml(os.path.join(DATA, "test_autoencoder_reference.yaml"),
                      {"inputs_m": ref_in.round(9).tolist(), "outputs_normalised": ref_out.astype(float).tolist()})
    print("final training loss %.2e; wrote %s" % (loss.item(), DATA))


if __name__ == "__main__":
    main()
