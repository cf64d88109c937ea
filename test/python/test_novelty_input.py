"""The autoencoder's input for an anchor absent from a message is the range that anchor
would report (its range error model applied to the predicted distance, as the network's
training ranges carry it), so that a nominal score does not depend on how the driver groups
its ranges: the same simulated run, all ranges in one message or one range per message
(round robin), replayed through replay_bag with the shipped lab model."""
import os

import numpy as np
import pytest

from conftest import REPO

pytest.importorskip("rosbag")

CONFIG = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")
RATIO = 1.5  # the target: one range per message within 1.5x of all ranges per message


def test_one_range_per_message_scores_as_all_ranges_in_one(tmp_path):
    from uwb_novelty_ekf import evaluation, simulator

    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "s3_infinite.yaml"))
    s["trajectory"]["duration"] = 40.0
    gt, epochs = simulator.simulate(s)
    medians = {}
    for grouping, round_robin in (("together", False), ("one_per_message", True)):
        bag = str(tmp_path / (grouping + ".bag"))
        simulator.write_bag(bag, gt, epochs, round_robin=round_robin)
        _, novelty, _ = evaluation.replay(bag, CONFIG, "novelty_full", str(tmp_path), novelty=True)
        medians[grouping] = evaluation.median_nominal_score(evaluation.read_ranges(novelty))
    assert medians["together"] > 0.0
    assert medians["one_per_message"] <= RATIO * medians["together"], medians
