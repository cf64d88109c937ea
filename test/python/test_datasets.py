"""Dataset importers on the real data in ../shared/datasets (as CI lays it out)."""
import os

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import bag_io, datasets

DATA = os.environ.get("UWB_DATASETS", os.path.join(REPO, "..", "shared", "datasets"))
needs_data = pytest.mark.skipif(not os.path.isdir(os.path.join(DATA, "lias_planar")),
                                reason="no ../shared/datasets next to the repository")


@pytest.fixture(scope="module")
def lias_mid():
    return datasets.read_lias(os.path.join(DATA, "lias_planar"), "mid")


@needs_data
def test_lias_tag_track_and_clock_offset(lias_mid):
    uwb_t, ranges, mocap_t, centroid, rotations = lias_mid
    assert ranges.shape[1] == 8 and np.isnan(ranges).any()  # a few rows lack a7
    z_down, _ = datasets.lias_tag_track(centroid, rotations, True)
    z_up, _ = datasets.lias_tag_track(centroid, rotations, False)
    spread_down = datasets.range_residual_spread(uwb_t, ranges, mocap_t, z_down, 0.0) / 8
    spread_up = datasets.range_residual_spread(uwb_t, ranges, mocap_t, z_up, 0.0) / 8
    assert spread_down < 0.06 < spread_up  # cm-resolution ranges: only one reading fits
    offset, _, _ = datasets.estimate_clock_offset(uwb_t, ranges, mocap_t, z_down)
    assert 0.0 < offset < 0.3
    # The estimator recovers a clock shift we add ourselves.
    shifted, _, _ = datasets.estimate_clock_offset(uwb_t - 0.4, ranges, mocap_t, z_down)
    assert shifted == pytest.approx(offset + 0.4, abs=0.02)


@needs_data
def test_lias_tag_offset_is_fitted_with_the_clock_offset(lias_mid):
    """The README's tag offset leaves a residual that turns with the heading: a body-frame
    offset of a few cm (fitted on fast and mid alike), fitted jointly with the clock."""
    uwb_t, ranges, mocap_t, centroid, rotations = lias_mid
    tag, yaw = datasets.lias_tag_track(centroid, rotations, True)
    coarse, _, _ = datasets.estimate_clock_offset(uwb_t, ranges, mocap_t, tag)
    clock, offset, sd, used, converged = datasets.estimate_tag_and_clock_offset(uwb_t, ranges, mocap_t, tag, yaw,
                                                                                coarse)
    assert converged and used > 0.95 * np.isfinite(ranges).sum()
    assert -0.06 < offset[0] < -0.02 and -0.05 < offset[1] < -0.02  # measured -4.1, -3.5 cm
    assert 0.15 < clock < 0.35 and sd < 0.07  # measured 0.250 s
    moved = tag.copy()
    moved[:, :2] += datasets._body_to_world(yaw, offset)
    assert (datasets.range_residual_spread(uwb_t, ranges, mocap_t, moved, clock)
            < datasets.range_residual_spread(uwb_t, ranges, mocap_t, tag, coarse) - 8 * 0.002)
    # The fit recovers a tag offset we add ourselves (with the moved point's velocity in the
    # clock's column it moves by that; with the track's own velocity, 4.8 mm and 24 ms off),
    # and a clock shift of 0.3 s from the same start (converged: one iteration is 1.3 cm
    # and 65 ms short).
    moved = tag.copy()
    moved[:, :2] += datasets._body_to_world(yaw, np.array([0.05, -0.02]))
    clock2, offset2, _, _, _ = datasets.estimate_tag_and_clock_offset(uwb_t, ranges, mocap_t, moved, yaw, coarse)
    assert offset2 == pytest.approx(offset - np.array([0.05, -0.02]), abs=0.0005)
    assert clock2 == pytest.approx(clock, abs=0.001)
    clock3, offset3, _, _, _ = datasets.estimate_tag_and_clock_offset(uwb_t - 0.3, ranges, mocap_t, tag, yaw, coarse)
    assert clock3 == pytest.approx(clock + 0.3, abs=0.002)
    assert offset3 == pytest.approx(offset, abs=0.0005)
    # Too few iterations: not converged, and it says so.
    assert not datasets.estimate_tag_and_clock_offset(uwb_t, ranges, mocap_t, tag, yaw, coarse, max_iterations=1)[4]


@needs_data
def test_lias_bag_carries_the_fitted_offsets(tmp_path, lias_mid):
    """The bag's ground truth is the tag's track moved by the fitted offset, its ranges'
    stamps the UWB stamps moved by the fitted clock offset (both on the mocap's clock, from
    1 s)."""
    bag = str(tmp_path / "mid.bag")
    summary = datasets.write_lias_bag(os.path.join(DATA, "lias_planar"), "mid", bag)
    uwb_t, ranges, mocap_t, centroid, rotations = lias_mid
    tag, yaw = datasets.lias_tag_track(centroid, rotations, True)
    assert summary["body_frame_z_down"] and summary["tag_offset_converged"]
    assert summary["clock_offset_s"] != summary["clock_offset_before_tag_offset_s"]
    expected = tag[:, :2] + datasets._body_to_world(yaw, np.array(summary["tag_offset_body_m"]))
    gt = bag_io.read_ground_truth(bag)
    order = np.argsort(mocap_t, kind="stable")
    assert len(gt) == len(mocap_t)
    np.testing.assert_allclose(gt[:, 0], mocap_t[order] - mocap_t[0] + 1.0, atol=1e-6)
    np.testing.assert_allclose(gt[:, 1:3], expected[order], atol=1e-6)
    t = uwb_t + summary["clock_offset_s"]
    inside = (t >= mocap_t[0]) & (t <= mocap_t[-1]) & np.isfinite(ranges).any(axis=1)
    stamps = np.array([s for s, _ in bag_io.read_range_messages(bag)])
    assert len(stamps) == inside.sum() == summary["range_messages"]
    np.testing.assert_allclose(stamps, np.sort(t[inside]) - mocap_t[0] + 1.0, atol=1e-6)


@needs_data
def test_labyrinth_bag(tmp_path):
    import rosbag

    bag = str(tmp_path / "labyrinth.bag")
    cfg = str(tmp_path / "labyrinth.yaml")
    summary = datasets.write_labyrinth_bag(os.path.join(DATA, "labyrinth"), bag, cfg)
    assert summary["range_messages"] == 233 and summary["anchors"] == ["105", "107", "108", "109"]
    with rosbag.Bag(bag) as b:
        topics = b.get_type_and_topic_info().topics
        assert topics["/uwb/ranges"].message_count == 233
        assert topics["/odom"].msg_type == "nav_msgs/Odometry"
        for _, msg, _ in b.read_messages(topics=["/uwb/ranges"]):
            assert len(msg.ranges) == 1  # asynchronous: one anchor per message
    gt = bag_io.read_ground_truth(bag)
    assert len(gt) == 233 and np.all(np.diff(gt[:, 0]) >= 0)
    import yaml
    c = yaml.safe_load(open(cfg))
    assert [a["id"] for a in c["anchors"]] == ["105", "107", "108", "109"] and c["mode"] == "static"


@needs_data
def test_labyrinth_full_splits_into_a_training_and_a_test_part(tmp_path):
    folder = os.path.join(DATA, "labyrinth_full")
    train = datasets.write_labyrinth_bag(folder, str(tmp_path / "train.bag"), str(tmp_path / "site.yaml"), end=300)
    test = datasets.write_labyrinth_bag(folder, str(tmp_path / "test.bag"), start=300)
    assert train["range_messages"] + test["range_messages"] == 7273  # the recording's ranges, none lost
    assert train["span_s"][1] < 300 <= test["span_s"][0] and test["span_s"][1] > 900
    gt = bag_io.read_ground_truth(str(tmp_path / "test.bag"))
    assert len(gt) == test["ground_truth"] and gt[0, 0] >= 300


@needs_data
def test_labyrinth_odometry_turns_the_way_the_ground_truth_does(tmp_path):
    """The imported wheel odometry's turn rate against the ground truth's (the heading of
    its motion over 0.5 s steps, while moving): the same sign and about the same scale.
    (Read as ROS's (v_right - v_left) / track, it had the wrong sign and twice the rate.)"""
    import math

    import rosbag

    bag = str(tmp_path / "part.bag")
    datasets.write_labyrinth_bag(os.path.join(DATA, "labyrinth_full"), bag, start=300, end=600)
    odom, gt = [], []
    with rosbag.Bag(bag) as b:
        for topic, m, _ in b.read_messages(topics=["/odom", "/ground_truth/pose"]):
            if topic == "/odom":
                q = m.pose.pose.orientation
                odom.append((m.header.stamp.to_sec(), 2 * math.atan2(q.z, q.w)))
            else:
                gt.append((m.header.stamp.to_sec(), m.pose.position.x, m.pose.position.y))
    odom, gt = np.array(odom), np.array(gt)
    t = np.arange(gt[0, 0] + 1.0, gt[-1, 0] - 1.0, 0.5)
    gx, gy = np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])
    speed = np.hypot(np.gradient(gx), np.gradient(gy)) / 0.5
    gt_rate = np.gradient(np.unwrap(np.arctan2(np.gradient(gy), np.gradient(gx)))) / 0.5
    odom_rate = np.gradient(np.interp(t, odom[:, 0], np.unwrap(odom[:, 1]))) / 0.5
    moving = (speed > 0.2) & (np.abs(gt_rate) < 3.0)
    # Both rates are noisy (the ground truth's heading is that of its motion): the true
    # scale lies between the two regression slopes; measured 0.72 and 1 / 1.05 (the
    # former reading: correlation -0.95, slope -0.42).
    assert np.corrcoef(odom_rate[moving], gt_rate[moving])[0, 1] > 0.8
    assert 0.6 < np.polyfit(odom_rate[moving], gt_rate[moving], 1)[0] < 1.2
    assert 0.8 < np.polyfit(gt_rate[moving], odom_rate[moving], 1)[0] < 1.4
