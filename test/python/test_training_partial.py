"""The trainer on a site whose anchors are heard locally (issue 33): no message holds every
anchor's range, so each message is a sample and an unheard anchor gets the range from a
reference position (partial_vectors.py). Real simulation and training (training.train,
replay_bag for the reference without ground truth) on the paper's lab with each anchor
heard only within 4.8 m of the tag: a median of 4 of the 6 anchors per message, 17 % of
the messages complete."""
import os
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from conftest import REPO
from uwb_novelty_ekf import partial_vectors, simulator, training

HEARING_RADIUS = 4.8  # m


def heard_locally(folder, k, duration=40.0):
    """A lab training run with the ranges beyond HEARING_RADIUS removed; (bag, site config)."""
    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "train_random_%d.yaml" % k))
    s["trajectory"]["duration"] = duration
    ids = s["lab"]["anchor_sets"][6]
    gt, epochs = simulator.simulate(s, anchor_ids=ids)
    position = {a["id"]: np.array(a["position"], float) for a in s["lab"]["anchors"]}
    local = []
    for t, ranges in epochs:
        tag = np.array([np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2]), s["lab"]["tag_height"]])
        local.append((t, [(a, r) for a, r in ranges if np.linalg.norm(position[a] - tag) < HEARING_RADIUS]))
    bag = os.path.join(str(folder), "local_%d.bag" % k)
    simulator.write_bag(bag, gt, local)
    cfg = os.path.join(str(folder), "site.yaml")
    simulator.write_site_config(cfg, s["lab"], ids)
    return bag, cfg, local


def test_heard_vectors_mark_what_was_not_heard_within_the_hold():
    messages = [(0.0, [("A", 1.0)]), (0.1, [("B", 2.0)]), (0.2, []), (0.5, [("A", 1.5), ("C", -1.0)])]
    stamps, rows = partial_vectors.heard_vectors(messages, ["A", "B", "C"], hold=0.15)
    np.testing.assert_array_equal(stamps, [0.0, 0.1, 0.5])  # the empty message is no sample
    np.testing.assert_array_equal(np.isfinite(rows), [[1, 0, 0], [1, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(rows[2, 0], 1.5)  # the invalid range of C is not heard


def test_coverage_counts_the_cells_where_each_anchor_was_heard():
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    heard = np.array([[1, 1], [1, 0], [1, 0], [1, 0]], bool)
    (n0, share0, cells0), (n1, share1, cells1) = partial_vectors.coverage(heard, xy, cells=2)
    assert (n0, share0, cells0) == (4, 1.0, 1.0)
    assert (n1, share1, cells1) == (1, 0.25, 0.25)


@pytest.fixture(scope="module")
def local_site(tmp_path_factory):
    """Two runs heard locally: folder, bags, the site's configuration (its path and
    contents), the anchors' ids and positions, each run's messages."""
    folder = tmp_path_factory.mktemp("local_site")
    runs = [heard_locally(folder, k) for k in (1, 2)]
    cfg = yaml.safe_load(open(runs[0][1]))
    return SimpleNamespace(folder=folder, bags=[b for b, _, _ in runs], cfg_path=runs[0][1], cfg=cfg,
                           ids=[a["id"] for a in cfg["anchors"]],
                           positions=np.array([a["position"] for a in cfg["anchors"]], float),
                           epochs=[e for _, _, e in runs])


@pytest.mark.parametrize("use_ground_truth", [True, False])
def test_a_site_heard_locally_trains_with_each_anchors_share(local_site, use_ground_truth):
    site = local_site
    folder, bags, cfg, ids, epochs = site.folder, site.bags, site.cfg, site.ids, site.epochs
    assert partial_vectors.complete_share(bags, ids) < partial_vectors.COMPLETE_SHARE
    lines = []
    out = os.path.join(str(folder), "gt" if use_ground_truth else "no_gt", "site.onnx")
    result = training.train(bags, ids, site.positions, cfg["tag_height"], out, epochs=15, config=cfg, calibrate=False,
                            use_ground_truth=use_ground_truth, log=lines.append)
    log = "\n".join(lines)
    assert ("ground truth)" in log) == use_ground_truth and ("(static filter)" in log) != use_ground_truth
    assert os.path.exists(os.path.splitext(out)[0] + "_coverage.png")
    sidecar = yaml.safe_load(open(result["sidecar"]))
    share = sidecar["training"]["heard_share"]
    # Each anchor's share of the samples is the share of messages it was heard in.
    for a in ids:
        expected = np.mean([any(x == a for x, _ in r) for _, r in epochs[0] + epochs[1] if r])
        assert share[a] == pytest.approx(expected, abs=0.03), a
    assert min(share.values()) < 0.7 and max(share.values()) > 0.95
    # The normalisation spans the heard ranges (within the radius), not the filled ones.
    assert max(sidecar["normalization"]["range_max"]) < HEARING_RADIUS + 0.6
    # The network reconstructs the heard ranges of a sample with filled inputs closely.
    assert result["percentiles"]["p95"] < 0.1


@pytest.mark.parametrize("use_ground_truth", [True, False])
def test_unheard_anchors_get_the_references_distance_and_the_sites_offset(local_site, use_ground_truth):
    site = local_site
    lines = []
    filled, truth, _, stamps, heard, xy = partial_vectors.load_filled(
        site.bags, site.ids, site.cfg["tag_height"], site.positions, site.cfg_path, str(site.folder),
        use_ground_truth=use_ground_truth,
        log=lines.append)
    assert len(filled) == len(stamps) == len(xy) and np.isfinite(truth).all()
    assert 0.2 < heard.mean() < 0.9  # some of each sample heard, some filled
    # Heard entries are the ranges (their error against the truth: the site's ~0.1-0.2 m
    # antenna delays, 3.5 cm noise, multipath), the filled ones one common offset on the
    # reference's distances: with ground truth exactly the true distance + that offset.
    heard_error = (filled - truth)[heard]
    offset = float(np.median(heard_error))
    assert 0.05 < offset < 0.3
    filled_error = (filled - truth)[~heard]
    if use_ground_truth:
        np.testing.assert_allclose(filled_error, offset, atol=1e-9)
    else:  # the uncalibrated static filter's path: within centimetres of the truth
        assert abs(np.median(filled_error) - offset) < 0.06 and np.percentile(np.abs(filled_error - offset), 95) < 0.2
    assert any("median offset of the heard ranges" in l for l in lines)


def test_a_site_where_every_anchor_is_heard_keeps_its_complete_vectors(tmp_path):
    from conftest import simulated_bag

    bag, s, _ = simulated_bag(tmp_path, "train_random_1.yaml", 20.0)
    ids = [a["id"] for a in s["lab"]["anchors"]]
    positions = np.array([a["position"] for a in s["lab"]["anchors"]], float)
    assert partial_vectors.complete_share([bag], ids) > 0.9
    lines = []
    training.train([bag], ids, positions, s["lab"]["tag_height"], str(tmp_path / "m.onnx"), epochs=5, calibrate=False,
                   log=lines.append)
    assert any(l.startswith("every anchor in each of the") for l in lines)
    assert not os.path.exists(str(tmp_path / "m_coverage.png"))


def test_ranges_beyond_max_range_are_a_warning():
    lines = []
    training.warn_above_max_range({"max_range": 100.0}, ["C0", "C1"], [80.0, 180.0], lines.append)
    assert len(lines) == 1 and lines[0].startswith("WARNING") and "C1 (180 m)" in lines[0] and "C0" not in lines[0]
    assert "at least 216 m" in lines[0]
    training.warn_above_max_range({"max_range": 200.0}, ["C0", "C1"], [80.0, 180.0], lines.append)
    assert len(lines) == 1
