"""The trainer calibrates the range error states (issue 30) on small simulated runs: real
training and calibration (train_autoencoder's training.train, replay_bag) on two 45 s runs
of the persistent_errors lab, once with its error field made shorter (1 m length scale,
so that the field's slow part is not the calibrated offsets': doc/results.md) and once
without a field, the same runs otherwise; the truth is the RUN.truth.yaml simulate writes
beside each bag."""
import os

import numpy as np
import pytest
import yaml

from conftest import REPO
from uwb_novelty_ekf import simulation_truth, simulator, training

SITE = os.path.join(REPO, "cfg", "scenarios", "persistent_errors", "lab")


def simulate_runs(folder, field):
    """Two nominal 45 s runs of the persistent_errors lab, with its field at 1 m length
    scale (field True) or none; their bags, truth files and the scenario."""
    bags, truths = [], []
    for k in (1, 2):
        s = simulator.load_scenario(os.path.join(SITE, "train_random_%d.yaml" % k))
        s["trajectory"]["duration"] = 45.0
        if field:
            s["lab"]["range_model"]["error_field"]["length_scale"] = 1.0
        else:
            s["lab"]["range_model"].pop("error_field")
        ids = s["lab"]["anchor_sets"][6]
        gt, epochs = simulator.simulate(s, anchor_ids=ids)
        bag = os.path.join(str(folder), "run_%d.bag" % k)
        simulator.write_bag(bag, gt, epochs)
        truth = simulation_truth.truth_path(bag)
        simulation_truth.write_truth(truth, simulation_truth.run_truth(s, ids, gt, s["seed"]))
        bags.append(bag)
        truths.append(simulation_truth.read_truth(truth))
    return bags, truths, s


def train(folder, bags, s, **kwargs):
    ids = s["lab"]["anchor_sets"][6]
    pos = np.array([a["position"] for a in s["lab"]["anchors"] if a["id"] in ids], float)
    logs = []
    r = training.train(bags, ids, pos, s["lab"]["tag_height"], os.path.join(str(folder), "m.onnx"), epochs=2,
                       log=logs.append, **kwargs)
    return r, yaml.safe_load(open(r["sidecar"]))["calibration"], logs


@pytest.fixture(scope="module")
def with_field(tmp_path_factory):
    folder = tmp_path_factory.mktemp("field")
    bags, truths, s = simulate_runs(folder, field=True)
    return train(folder, bags, s) + (truths,)


def test_on_a_site_with_an_error_field_the_states_are_fitted_near_the_truth_and_judged(with_field):
    """The fit finds the field; the honesty check then runs with and without the states,
    and here (two 45 s runs, a field the first-order model fits poorly) drops them: with
    them no process noise is honest in every stretch, without them one is."""
    _, cal, logs, truths = with_field
    field_sd = np.mean([a["field_sd_m"] for t in truths for a in t["range"]["anchors"].values()])
    field_tau = np.mean([a["field_time_constant_s"] for t in truths for a in t["range"]["anchors"].values()])
    assert field_sd > 0.05 and field_tau > 1.0  # the field is there
    states = cal["report"]["range_error_states"]
    assert states["sigma"] == pytest.approx(field_sd, rel=0.3)
    assert field_tau / 2.0 <= states["time_constant"] <= 2.0 * field_tau
    assert 0.02 < states["white_sigma"] < 0.045  # the simulator's white noise is 3.5 cm
    # the honesty check ran with and without the states, and the log says how the noises changed
    assert "accel_noise_density" in states["noises_without_the_states"]
    assert any(line.startswith("chosen noises with the range error states") for line in logs)
    assert any(line.startswith("without the range error states: accel_noise_density") for line in logs)
    # ... and dropped them: the calibration is the one without them
    assert states["choice"] == "not modelled" and "honest" in states["why"], states["why"]
    assert any(line.startswith("range error states: not kept") for line in logs)
    assert cal["range_error_sigma"] == 0.0 and cal["range_error_time_constant"] == 0.0
    without = states["variances_without_the_states"]
    assert cal["static_variance"] == pytest.approx(without["static_variance"]) == pytest.approx(cal["variance_min"])
    assert without["static_variance"] > 2.0 * states["white_sigma"] ** 2  # the whole error's, not the white part


def test_the_sidecars_states_reach_the_filter(with_field, tmp_path):
    """replay_bag applies a sidecar's range_error_sigma (the fitted one, written into a copy
    of the sidecar): its replay differs from one with the key set to 0 in the configuration
    (a key set there wins)."""
    from uwb_novelty_ekf import evaluation

    r, cal, _, _ = with_field
    states = cal["report"]["range_error_states"]
    sidecar = yaml.safe_load(open(r["sidecar"]))
    sidecar["calibration"].update(range_error_sigma=states["sigma"], range_error_time_constant=states["time_constant"])
    model = str(tmp_path / "m.onnx")
    os.symlink(os.path.splitext(r["sidecar"])[0] + ".onnx", model)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(sidecar))
    ids = sidecar["anchor_ids"]
    s = simulator.load_scenario(os.path.join(SITE, "train_random_1.yaml"))
    anchors = {a["id"]: a for a in s["lab"]["anchors"]}
    bag = os.path.join(os.path.dirname(r["sidecar"]), "run_1.bag")
    estimates = []
    for extra in ({}, {"range_error_sigma": 0.0}):
        config = tmp_path / ("site%d.yaml" % len(extra))
        config.write_text(yaml.safe_dump(dict({"world_frame": "map", "tag_height": s["lab"]["tag_height"],
                                               "model": model, "anchors": [{"id": a, "position": anchors[a]["position"]}
                                                                           for a in ids]}, **extra)))
        est, _, _ = evaluation.run_replay_bag(bag, str(config), "static", {}, str(tmp_path / ("r%d" % len(extra))))
        estimates.append(open(est).read())
    assert estimates[0] != estimates[1]


def test_on_the_same_runs_without_a_field_the_states_are_not_chosen(tmp_path):
    bags, truths, s = simulate_runs(tmp_path, field=False)
    assert all(a["field_sd_m"] == 0.0 for t in truths for a in t["range"]["anchors"].values())
    _, cal, logs = train(tmp_path, bags, s)[:3]
    assert cal["range_error_sigma"] == 0.0 and cal["range_error_time_constant"] == 0.0
    states = cal["report"]["range_error_states"]
    assert states["choice"] == "not modelled" and states["why"].startswith("not modelled")
    assert "variances_without_the_states" not in states and "noises_without_the_states" not in states
    assert not any(line.startswith("chosen noises with the range error states") for line in logs)


def test_without_ground_truth_the_states_are_fitted_from_out_of_sample_residuals(with_field, tmp_path):
    """--no-ground-truth: the noise and the states come from each anchor's ranges against
    the path of the other anchors (held_out_anchors.py, issue 32), not from the solved
    path's own residuals; both sigmas are logged, and the states find the field."""
    bags = [os.path.join(os.path.dirname(with_field[0]["sidecar"]), "run_%d.bag" % k) for k in (1, 2)]
    truths = with_field[3]
    field_sd = np.mean([a["field_sd_m"] for t in truths for a in t["range"]["anchors"].values()])
    s = simulator.load_scenario(os.path.join(SITE, "train_random_1.yaml"))
    _, cal, logs = train(tmp_path, bags, s, use_ground_truth=False)[:3]
    assert cal["source"] == "self_calibration"
    measured = [line for line in logs if line.startswith("out-of-sample residuals")]
    assert len(measured) == 1
    used, total = (int(v) for v in measured[0].split("): ")[1].split(" ranges")[0].split(" of "))
    assert used > 0.9 * total  # six anchors round the lab: the others determine the path nearly everywhere
    both = [line for line in logs if line.startswith("range sigma per anchor, in-sample")]
    assert len(both) == 1 and both[0].split("out-of-sample: ")[1].count(" / ") == 6
    fitted = [line for line in logs if line.startswith("range error states (out-of-sample residuals")]
    assert len(fitted) == 1
    states = cal["report"]["range_error_states"]
    assert states["sigma"] == pytest.approx(field_sd, rel=0.5), fitted[0]
    assert 0.02 < states["white_sigma"] < 0.05  # the simulator's white noise is 3.5 cm
    assert len(cal["report"]["range_sigma_in_sample_per_anchor"]) == 6
