"""Training on a tiny bag for one epoch gives a model that the C++ runner (score_ranges,
the same Autoencoder class as the filter) loads and that reproduces PyTorch's outputs."""
import os
import subprocess

import numpy as np
import pytest
import torch
import yaml

from conftest import REPO, simulated_bag
from uwb_novelty_ekf import training
from uwb_novelty_ekf.autoencoder_model import normalise

TOOLS = os.environ.get("UWB_TOOLS_DIR", os.path.join(REPO, ".ws", "devel", "lib", "uwb_novelty_ekf"))


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    work = tmp_path_factory.mktemp("training")
    bag, s, epochs = simulated_bag(work, "train_random_1.yaml", 12.0, "tiny.bag")
    ids = [a["id"] for a in s["lab"]["anchors"]]
    pos = np.array([a["position"] for a in s["lab"]["anchors"]], float)
    out = str(work / "tiny.onnx")
    result = training.train([bag], ids, pos, s["lab"]["tag_height"], out, epochs=1, log=lambda *_: None)
    return out, result, ids, epochs


def test_training_writes_model_sidecar_and_loss_curve(tiny_model):
    out, result, ids, _ = tiny_model
    assert os.path.getsize(out) > 1000
    side = yaml.safe_load(open(result["sidecar"]))
    assert side["anchor_ids"] == ids
    assert len(side["normalization"]["range_min"]) == len(ids)
    assert all(lo < hi for lo, hi in zip(side["normalization"]["range_min"], side["normalization"]["range_max"]))
    assert side["training"]["epochs"] == 1 and side["training"]["architecture"] == [6, 15, 30, 15, 6]
    assert set(side["score_percentiles"]) >= {"p50", "p95", "p99", "mean"}
    assert "m" in side["bias_fit"] and "q" in side["bias_fit"]
    assert 0.0 < side["bias_fit"]["q"] < 0.5  # the simulated antenna delays are ~0.1 m
    assert os.path.getsize(result["loss_png"]) > 1000
    assert result["opencv_max_abs_diff"] <= 1e-5


def test_cpp_runner_reproduces_pytorch(tiny_model, tmp_path):
    out, result, ids, epochs = tiny_model
    side = yaml.safe_load(open(result["sidecar"]))
    lo, hi = np.array(side["normalization"]["range_min"]), np.array(side["normalization"]["range_max"])
    rows = np.array([[dict(r)[a] for a in ids] for _, r in epochs if len(r) == len(ids)][:50])
    rows[10:20, 3] += 0.7  # some novel inputs too
    csv_in = tmp_path / "ranges.csv"
    csv_in.write_text(",".join(ids[::-1]) + "\n" + "\n".join(",".join("%.9f" % v for v in r[::-1]) for r in rows))
    csv_out = tmp_path / "scores.csv"
    subprocess.run([os.path.join(TOOLS, "score_ranges"), "--model", out, "--input", str(csv_in),
                    "--output", str(csv_out)], check=True)
    cpp = np.loadtxt(csv_out, delimiter=",", skiprows=1)
    x = torch.tensor(normalise(rows, lo, hi), dtype=torch.float32)
    with torch.no_grad():
        ref = result["model"](x).numpy().astype(float)
    n = len(ids)
    recon_norm = (cpp[:, :n] - lo) / (hi - lo)
    assert np.max(np.abs(recon_norm - ref)) <= 1e-5
    assert np.max(np.abs(cpp[:, n:] - np.abs(ref - x.numpy()))) <= 1e-5


def test_cpp_runner_refuses_a_csv_without_the_models_anchors(tiny_model, tmp_path):
    out = tiny_model[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("A0,A1\n1,2\n")
    proc = subprocess.run([os.path.join(TOOLS, "score_ranges"), "--model", out, "--input", str(bad),
                           "--output", str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "no column for anchor 'A2'" in proc.stderr


def test_too_little_data_is_a_clear_error(tmp_path):
    bag, _, _ = simulated_bag(tmp_path, "train_random_1.yaml", 12.0)
    with pytest.raises(ValueError, match="complete range vectors"):
        training.train([bag], ["X0", "X1", "X2"], np.zeros((3, 3)), 0.3, str(tmp_path / "m.onnx"), log=lambda *_: None)
