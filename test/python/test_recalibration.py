"""recalibrate on simulated runs of the lab whose A3 changed (cfg/scenarios/drift,
shortened): the changed anchor found by its leave-one-out check and refitted (a new
offset, a new position), the unchanged ones left alone, the autoencoder fine-tuned with
its validation loss recorded, and the configurations it refuses; a model without a
calibration, an anchor that stopped ranging, the drift monitor off, and what it cannot
judge."""
import os
import re
import shutil
import subprocess
import sys

import pytest
import yaml

from conftest import REPO

pytest.importorskip("torch")
from uwb_novelty_ekf import bag_io, evaluation, recalibration, simulator  # noqa: E402

CONFIG = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")
A3 = [6.45, 3.45, 2.35]
SCRIPT = os.path.join(REPO, "scripts", "recalibrate")


def changed_run(folder, change, name, a3_silent_from=None):
    """70 s of the drift set's trajectory, A3 changed from 10 s on (and silent from
    `a3_silent_from` s on: a flat battery); the part after the change, 15-71 s."""
    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "drift", "d0_unchanged.yaml"))
    s["trajectory"]["duration"] = 70.0
    if change:
        s["anchor_changes"] = [dict(anchor="A3", at=10.0, **change)]
    gt, epochs = simulator.simulate(s, anchor_ids=s["lab"]["anchor_sets"][6])
    if a3_silent_from is not None:
        epochs = [(t, [r for r in ranges if r[0] != "A3" or t < a3_silent_from]) for t, ranges in epochs]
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


def recalibrated_offset(folder, name, **settings):
    """recalibrate (no fine-tuning) of A3's 0.4 m offset with the lab's configuration and
    `settings` on top: (configuration, recent bag, output configuration, changed, log)."""
    with open(CONFIG) as f:
        cfg = dict(yaml.safe_load(f), model=os.path.join(REPO, "models", "lab_6_anchors.onnx"), **settings)
    config = str(folder / (name + ".yaml"))
    with open(config, "w") as f:
        yaml.safe_dump(cfg, f)
    recent = changed_run(folder, {"offset": 0.4}, "offset")
    out = str(folder / "new" / "site.yaml")
    lines = []
    changed = recalibration.recalibrate([recent], config, out, fine_tune_epochs=0, log=lines.append)
    return config, recent, out, changed, lines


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


def script_env():
    """The environment the script needs: the package's sources behind the devel space."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"),
                                                                     os.path.join(REPO, "src")])))


def format_1_model(folder):
    """The lab's model with a sidecar as written before the site calibration (format 1, no
    `calibration`), and a configuration that uses it."""
    os.makedirs(folder)
    shutil.copyfile(os.path.join(REPO, "models", "lab_6_anchors.onnx"), os.path.join(folder, "old.onnx"))
    with open(os.path.join(REPO, "models", "lab_6_anchors.yaml")) as f:
        sidecar = yaml.safe_load(f)
    sidecar = dict({k: v for k, v in sidecar.items() if k != "calibration"}, format_version=1)
    with open(os.path.join(folder, "old.yaml"), "w") as f:
        yaml.safe_dump(sidecar, f)
    with open(CONFIG) as f:
        cfg = dict(yaml.safe_load(f), model="old.onnx")
    config = os.path.join(folder, "site.yaml")
    with open(config, "w") as f:
        yaml.safe_dump(cfg, f)
    return config


def test_a_model_without_calibration_gets_the_offsets_it_reports_and_nothing_else(tmp_path):
    config = format_1_model(str(tmp_path / "old"))
    recent = changed_run(tmp_path, {"offset": 0.4}, "offset")
    out = str(tmp_path / "new" / "site.yaml")
    lines = []
    changed = recalibration.recalibrate([recent], config, out, fine_tune_epochs=0, log=lines.append)
    # Never calibrated, the offsets are all it can refit: an offset error would look like a move.
    assert "A3" in changed and all(c[0] == "offset" for c in changed.values()), "\n".join(lines)
    assert positions(out) == positions(CONFIG)
    # Every offset it reports is in the new sidecar, and no other.
    ids, new = list(positions(CONFIG)), sidecar_bias(out)
    assert new == [pytest.approx(changed[a][3], abs=1e-9) if a in changed else 0.0 for a in ids]
    # The filter also removes its uncalibrated nominal novelty bias (bias_offset, plus the
    # slope's share of a nominal score): with it, A3's offset is the site's calibrated one
    # 0.4 m longer, the others' the site's.
    nominal = evaluation.core_parameters()["bias_offset"]["default"]
    site = sidecar_bias(CONFIG)
    assert new[3] + nominal - site[3] == pytest.approx(0.4, abs=0.05)
    assert all(abs(new[i] + nominal - site[i]) < 0.06 for i, a in enumerate(ids) if a in changed and a != "A3")
    # ... and in force: replayed with the new configuration, A3 no longer drifts.
    assert "A3" not in recalibration.drift_verdict(recent, out, str(tmp_path))[0]


def test_an_anchor_that_stopped_ranging_is_judged_on_the_ranges_it_gave(tmp_path):
    # A3's offset changed, then its battery died 20 s into the 56 s recording: all of its
    # ranges in the recording's first half.
    recent = changed_run(tmp_path, {"offset": 0.4}, "flat_battery", a3_silent_from=35.0)
    out = str(tmp_path / "new" / "site.yaml")
    lines = []
    changed = recalibration.recalibrate([recent], CONFIG, out, fine_tune_epochs=0, log=lines.append)
    assert list(changed) == ["A3"] and changed["A3"][0] == "offset", "\n".join(lines)
    assert sidecar_bias(out)[3] - sidecar_bias(CONFIG)[3] == pytest.approx(0.4, abs=0.05)


def test_with_the_drift_monitor_off_every_anchor_is_still_checked(tmp_path):
    # The configuration also sets anchor_bias itself (the calibration's): it wins over the
    # sidecar's, so the new offset must be written there too.
    config, recent, out, changed, lines = recalibrated_offset(tmp_path, "monitor_off", drift_threshold=0,
                                                              anchor_bias=sidecar_bias(CONFIG))
    assert list(changed) == ["A3"] and changed["A3"][0] == "offset", "\n".join(lines)
    assert any("no verdict" in line and "drift_threshold 0" in line for line in lines)
    with open(out) as f:
        written = yaml.safe_load(f)["anchor_bias"]
    assert written == sidecar_bias(out)
    assert written[3] - sidecar_bias(CONFIG)[3] == pytest.approx(0.4, abs=0.05) and written[:3] == sidecar_bias(CONFIG)[:3]


def test_an_anchor_it_cannot_judge_is_reported_and_only_nothing_judged_fails(tmp_path):
    recent = changed_run(tmp_path, None, "a3_silent", a3_silent_from=16.5)  # 15 ranges of A3
    out = str(tmp_path / "new" / "site.yaml")
    run = lambda *extra: subprocess.run([sys.executable, SCRIPT, "--bag", recent, "--config", CONFIG, "--config-output",
                                         out, "--fine-tune-epochs", "0"] + list(extra),
                                        capture_output=True, text=True, env=script_env())
    proc = run("--anchors", "A3")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr + proc.stdout
    assert re.search(r"error: nothing could be judged.*A3: only \d+ ranges", proc.stderr), proc.stderr
    assert not os.path.exists(out)
    proc = run()  # the other anchors can be judged
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"A3: not judged: only \d+ ranges", proc.stdout), proc.stdout
    assert os.path.exists(out)


def test_ranges_that_fill_only_one_half_are_not_judged_and_say_why():
    import numpy as np

    # 24 ranges in the first half of the anchor's ranging time, one at its end.
    stamps = np.r_[np.arange(24) * 0.1, 10.0]
    tag = np.column_stack([1.0 + 0.1 * stamps, np.full(len(stamps), 1.0)])
    position = np.array(A3)
    ranges = np.sqrt(np.sum((tag - position[:2]) ** 2, axis=1) + (0.3 - position[2]) ** 2) + 0.2
    obs = {"half": np.minimum((2 * stamps / stamps.max()).astype(int), 1).astype(float), "range": ranges, "tag": tag}
    with pytest.raises(ValueError, match="held out"):
        recalibration.refit_anchor(obs, position, 0.0, 0.0, 0.3)
    assert re.search(r"its 25 ranges fall in the halves .* as 24/1", recalibration.why_not_judged(obs))
    obs["half"] = (np.arange(len(stamps)) % 2).astype(float)  # both halves filled: judged
    assert recalibration.why_not_judged(obs) is None
    assert recalibration.refit_anchor(obs, position, 0.0, 0.0, 0.3)[0] == "offset"


def test_the_help_says_which_anchors_are_checked_and_what_a_move_keeps():
    proc = subprocess.run([sys.executable, SCRIPT, "--help"], capture_output=True, text=True, env=script_env())
    assert proc.returncode == 0, proc.stderr
    text = " ".join(proc.stdout.split())
    # With four or more anchors every one is checked, not only those the drift monitor flags.
    assert "else every anchor when there are four or more" in text
    assert "(default: every anchor with four or more, else those the drift monitor flags)" in text
    # A move keeps the anchor's offset.
    assert "a new position and offset" not in text and "(its offset kept" in text


def test_with_paper_defaults_the_new_offsets_go_where_they_are_in_force(tmp_path):
    # paper_defaults ignores the sidecar's calibration: an offset written only there would
    # be reported and never applied.
    config, recent, out, changed, lines = recalibrated_offset(tmp_path, "paper", paper_defaults=True)
    assert "A3" in changed, "\n".join(lines)
    with open(out) as f:
        written = yaml.safe_load(f)
    assert written["anchor_bias"][3] == pytest.approx(changed["A3"][3], abs=1e-9)
    assert "A3" in recalibration.drift_verdict(recent, config, str(tmp_path))[0]
    assert "A3" not in recalibration.drift_verdict(recent, out, str(tmp_path))[0]


def test_the_nominal_bias_taken_off_is_the_configured_modes(tmp_path):
    # A never calibrated model: novelty_full removes its default novelty bias (bias_offset
    # plus the slope's share of a nominal score) from every range, novelty_cov none, static
    # mode static_bias. The candidates' offsets must not count again what the mode in use
    # removes, nor miss what it does not.
    config = format_1_model(str(tmp_path / "old"))
    with open(config) as f:
        cfg = yaml.safe_load(f)
    recent = changed_run(tmp_path, None, "nominal")
    ids = list(positions(CONFIG))
    measured = {}
    for mode, extra in (("novelty_full", {}), ("novelty_cov", {}), ("static", {"static_bias": 0.05})):
        path = str(tmp_path / ("%s.yaml" % mode))
        with open(path, "w") as f:
            yaml.safe_dump(dict(cfg, mode=mode, model=os.path.join(str(tmp_path / "old"), "old.onnx"), **extra), f)
        measured[mode] = recalibration.nominal_novelty_bias([recent], path, [0.0] * len(ids), ids, str(tmp_path))
    nominal = evaluation.core_parameters()["bias_offset"]["default"]
    assert measured["novelty_full"] == pytest.approx(nominal, abs=0.03)
    assert measured["novelty_cov"] == pytest.approx(0.0, abs=1e-9)
    assert measured["static"] == pytest.approx(0.05, abs=1e-9)
