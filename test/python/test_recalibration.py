"""recalibrate on simulated runs of the lab whose A3 changed (cfg/scenarios/drift,
shortened): the changed anchor found by its leave-one-out check and refitted (a new
offset, a new position), the unchanged ones left alone, the autoencoder fine-tuned with
its validation loss recorded, and the configurations it refuses."""
import os

import pytest
import yaml

from conftest import REPO

pytest.importorskip("torch")
from uwb_novelty_ekf import bag_io, recalibration, simulator  # noqa: E402

CONFIG = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")
A3 = [6.45, 3.45, 2.35]


def changed_run(folder, change, name):
    """70 s of the drift set's trajectory, A3 changed from 10 s on; the part after the change."""
    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "drift", "d0_unchanged.yaml"))
    s["trajectory"]["duration"] = 70.0
    if change:
        s["anchor_changes"] = [dict(anchor="A3", at=10.0, **change)]
    gt, epochs = simulator.simulate(s, anchor_ids=s["lab"]["anchor_sets"][6])
    bag = os.path.join(str(folder), name + ".bag")
    simulator.write_bag(bag, gt, epochs)
    return bag_io.slice_bag(bag, os.path.join(str(folder), name + "_recent.bag"), 15.0, 71.0)


def positions(config):
    with open(config) as f:
        return {a["id"]: a["position"] for a in yaml.safe_load(f)["anchors"]}


def sidecar_bias(config):
    cfg_dir = os.path.dirname(config)
    with open(config) as f:
        model = yaml.safe_load(f)["model"]
    with open(os.path.join(cfg_dir, os.path.splitext(model)[0] + ".yaml")) as f:
        return yaml.safe_load(f)["calibration"]["anchor_bias"]


def test_an_offset_is_refitted_and_the_others_left_alone(tmp_path):
    recent = changed_run(tmp_path, {"offset": 0.4}, "offset")
    out = str(tmp_path / "new" / "site.yaml")
    lines = []
    changed = recalibration.recalibrate([recent], CONFIG, out, fine_tune_epochs=5, log=lines.append)
    assert list(changed) == ["A3"] and changed["A3"][0] == "offset", "\n".join(lines)
    old, new = sidecar_bias(CONFIG), sidecar_bias(out)
    assert new[3] - old[3] == pytest.approx(0.4, abs=0.05)
    assert [b for i, b in enumerate(new) if i != 3] == [b for i, b in enumerate(old) if i != 3]
    assert positions(out) == positions(CONFIG)
    with open(os.path.join(str(tmp_path / "new"), "site_model.yaml")) as f:
        record = yaml.safe_load(f)["recalibration"]
    tuning = record["fine_tuning"]
    assert tuning["epochs"] == 5 and tuning["validation_mse_after"] < tuning["validation_mse_before"]
    assert any("validation MSE" in line for line in lines)


def test_a_move_is_resurveyed_and_an_unchanged_site_stays(tmp_path):
    recent = changed_run(tmp_path, {"move": [0.3, -0.4, 0.0]}, "moved")
    out = str(tmp_path / "moved" / "site.yaml")
    changed = recalibration.recalibrate([recent], CONFIG, out, fine_tune_epochs=0, log=lambda *_: None)
    assert list(changed) == ["A3"] and changed["A3"][0] == "moved"
    moved = positions(out)["A3"]
    assert moved[0] == pytest.approx(A3[0] + 0.3, abs=0.1) and moved[1] == pytest.approx(A3[1] - 0.4, abs=0.1)
    assert moved[2] == A3[2]
    assert sidecar_bias(out) == sidecar_bias(CONFIG)
    same = changed_run(tmp_path, None, "unchanged")
    out = str(tmp_path / "same" / "site.yaml")
    assert recalibration.recalibrate([same], CONFIG, out, log=lambda *_: None) == {}
    assert positions(out) == positions(CONFIG) and sidecar_bias(out) == sidecar_bias(CONFIG)


def test_refusals(tmp_path):
    recent = str(tmp_path / "none.bag")
    with open(CONFIG) as f:
        cfg = yaml.safe_load(f)
    no_model = tmp_path / "no_model.yaml"
    no_model.write_text(yaml.safe_dump({k: v for k, v in cfg.items() if k != "model"}))
    with pytest.raises(ValueError, match="no model"):
        recalibration.recalibrate([recent], str(no_model), str(tmp_path / "o.yaml"))
    with pytest.raises(ValueError, match="overwrite the one in use"):
        recalibration.recalibrate([recent], CONFIG, str(tmp_path / "o.yaml"),
                                  model_output=os.path.join(REPO, "models", "lab_6_anchors.onnx"))
    with pytest.raises(ValueError, match="A9"):
        recalibration.recalibrate([recent], CONFIG, str(tmp_path / "o.yaml"), anchors=["A9"])
