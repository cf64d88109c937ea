"""Simulator: geometry, NLoS only where the path is blocked, time windows, determinism,
bag contents."""
import copy
import os

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import bag_io, geometry, simulator

SCENARIOS = os.path.join(REPO, "cfg", "scenarios")


def test_segment_intersection():
    assert geometry.segments_intersect((0, 0), (2, 2), (0, 2), (2, 0))
    assert not geometry.segments_intersect((0, 0), (1, 1), (2, 0), (3, 1))
    assert geometry.segments_intersect((0, 0), (2, 0), (1, 0), (3, 0))  # collinear overlap
    assert not geometry.segments_intersect((0, 0), (1, 0), (2, 0), (3, 0))  # collinear apart
    assert geometry.segments_intersect((0, 0), (1, 0), (1, 0), (1, 5))  # touching end


def test_segment_polygon_crossing():
    square = [[1, -1], [2, -1], [2, 1], [1, 1]]
    t0, t1 = geometry.segment_polygon_crossing((0, 0), (4, 0), square)
    assert t0 == pytest.approx(0.25) and t1 == pytest.approx(0.5)
    assert geometry.segment_polygon_crossing((0, 2), (4, 2), square) is None
    # Concave polygon (a U): a segment through the notch misses it.
    u_shape = [[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]]
    assert geometry.segment_polygon_crossing((1.5, 4), (1.5, 1.5), u_shape) is None
    assert geometry.segment_polygon_crossing((1.5, 4), (1.5, 0.5), u_shape) is not None


def test_path_through_prism_respects_the_height():
    plate = [[1, -1], [1.1, -1], [1.1, 1], [1, 1]]
    assert geometry.path_through_prism((0, 0, 0.3), (2, 0, 0.3), plate, 1.0) == pytest.approx(0.1)
    assert geometry.path_through_prism((0, 0, 1.5), (2, 0, 1.5), plate, 1.0) == 0.0  # passes over it
    assert geometry.path_through_prism((0, 2, 0.3), (2, 2, 0.3), plate, 1.0) == 0.0  # beside it


def _scenario(name):
    return simulator.load_scenario(os.path.join(SCENARIOS, name))


def _errors(scenario, anchor, t_from=0.0, t_to=1e9):
    gt, epochs = simulator.simulate(scenario)
    pos = {a["id"]: np.array(a["position"]) for a in scenario["lab"]["anchors"]}
    out = []
    for t, ranges in epochs:
        if not (t_from <= t < t_to):
            continue
        xy = bag_io.interpolate_ground_truth(np.column_stack([gt[:, 0], gt[:, 1], gt[:, 2]]), [t])[0]
        for a, r in ranges:
            if a == anchor:
                out.append(r - np.linalg.norm(np.array([xy[0], xy[1], scenario["lab"]["tag_height"]]) - pos[a]))
    return np.array(out)


def test_plate_makes_nlos_only_while_it_is_there():
    s5 = _scenario("s5_rectangle_plate_a2.yaml")
    before, during, after = _errors(s5, "A2", 0, 15), _errors(s5, "A2", 15, 40), _errors(s5, "A2", 40, 60)
    assert np.median(during) > np.median(before) + 0.1
    assert abs(np.median(after) - np.median(before)) < 0.05
    # Other anchors are unaffected by the plate in front of A2.
    a0_during = _errors(s5, "A0", 15, 40)
    assert abs(np.median(a0_during) - np.median(_errors(s5, "A0", 0, 15))) < 0.05
    # Missing ranges: the plate drops some of A2's ranges, not the others'.
    assert len(during) < 0.97 * len(a0_during)


def test_nlos_only_where_the_segment_is_blocked():
    s = _scenario("s1_line.yaml")
    lab = s["lab"]
    obstacle = simulator.resolve_obstacle({"name": "box", "material": "metal", "shape": "box",
                                           "center": [3.0, 0.5], "size": [0.4, 0.4], "height": 2.5},
                                          {}, lab["area"])
    model = simulator.RangeModel(lab, [obstacle], np.random.default_rng(0))
    quiet = copy.deepcopy(lab)
    quiet["range_model"]["los_sigma"] = 0.0
    quiet["range_model"]["outlier_rate"] = 0.0
    quiet["materials"]["metal"].update(sigma=0.0, tail_prob=0.0, missing=0.0)
    model = simulator.RangeModel(quiet, [obstacle], np.random.default_rng(0))
    clear = simulator.RangeModel(quiet, [], np.random.default_rng(0))
    anchor = np.array([3.0, -0.95, 2.1])
    blocked_tag = np.array([3.0, 1.5, 0.3])  # the box is between the tag and the anchor
    free_tag = np.array([0.8, 1.5, 0.3])
    assert model.measure(blocked_tag, anchor, 0.0, 0.0) > clear.measure(blocked_tag, anchor, 0.0, 0.0) + 0.02
    assert model.measure(free_tag, anchor, 0.0, 0.0) == pytest.approx(clear.measure(free_tag, anchor, 0.0, 0.0))
    # LoS with no noise: distance + multipath (>= 0), and the multipath is smooth.
    d = np.linalg.norm(free_tag - anchor)
    r1 = clear.measure(free_tag, anchor, 0.0, 0.0)
    r2 = clear.measure(free_tag + [0.01, 0, 0], anchor, 0.0, 0.0)
    assert d <= r1 < d + 0.2
    assert abs(r2 - r1) < 0.02


def test_time_windowed_obstacle():
    plate = {"active": [10.0, 20.0]}
    assert not simulator.obstacle_active(plate, 9.99)
    assert simulator.obstacle_active(plate, 10.0)
    assert not simulator.obstacle_active(plate, 20.0)
    assert simulator.obstacle_active({"active": None}, 123.0)


def test_trajectory_respects_the_robot_limits():
    s = _scenario("s4_random_cabinet.yaml")
    gt = simulator.trajectory(s["trajectory"], s["lab"]["area"], s["lab"]["robot"], 100.0)
    speed = np.hypot(gt[:, 4], gt[:, 5])
    assert gt[-1, 0] == pytest.approx(80.0, abs=0.05)
    assert speed.max() <= s["lab"]["robot"]["max_speed"] + 0.05
    accel = (speed[10:] - speed[:-10]) / 0.1  # over 0.1 s
    assert np.percentile(np.abs(accel), 99) <= s["lab"]["robot"]["max_accel"] * 1.2
    x0, y0, x1, y1 = s["lab"]["area"]
    assert gt[:, 1].min() >= x0 - 1e-6 and gt[:, 1].max() <= x1 + 1e-6
    assert gt[:, 2].min() >= y0 - 1e-6 and gt[:, 2].max() <= y1 + 1e-6


def test_deterministic_per_seed():
    s = _scenario("s9_infinite_two_anchors.yaml")
    _, a = simulator.simulate(s)
    _, b = simulator.simulate(s)
    _, c = simulator.simulate(s, seed=12345)
    assert a == b
    assert a != c


def test_fewer_anchors_share_the_same_ranges():
    s = _scenario("s5_rectangle_plate_a2.yaml")
    _, six = simulator.simulate(s, anchor_ids=s["lab"]["anchor_sets"][6])
    _, four = simulator.simulate(s, anchor_ids=s["lab"]["anchor_sets"][4])
    for (t6, r6), (t4, r4) in zip(six, four):
        assert t6 == t4
        assert [r for r in r6 if r[0] in s["lab"]["anchor_sets"][4]] == r4


@pytest.mark.parametrize("round_robin", [False, True])
def test_bag_contents_follow_the_interfaces(tmp_path, round_robin):
    import rosbag

    s = _scenario("s2_rectangle.yaml")
    s["trajectory"]["duration"] = 5.0
    gt, epochs = simulator.simulate(s)
    path = str(tmp_path / "s2.bag")
    simulator.write_bag(path, gt, epochs, round_robin=round_robin)
    with rosbag.Bag(path) as bag:
        info = bag.get_type_and_topic_info()
        assert info.topics["/uwb/ranges"].msg_type == "uwb_novelty_ekf/UwbRanges"
        assert info.topics["/ground_truth/pose"].msg_type == "geometry_msgs/PoseStamped"
        assert info.topics["/ground_truth/pose"].frequency >= 50.0
        last = {}
        n_ranges = 0
        for topic, msg, t in bag.read_messages():
            stamp = msg.header.stamp.to_sec()
            assert stamp >= last.get(topic, -1.0)  # monotonic per topic
            assert t.to_sec() == pytest.approx(stamp)
            last[topic] = stamp
            if topic == "/uwb/ranges":
                assert msg.header.frame_id == "uwb_tag"
                assert all(r.anchor_id in {"A0", "A1", "A2", "A3", "A4", "A5"} and r.range > 0 for r in msg.ranges)
                assert len(msg.ranges) == 1 if round_robin else len(msg.ranges) >= 1
                n_ranges += len(msg.ranges)
            else:
                assert msg.header.frame_id == "map"
    assert n_ranges == sum(len(r) for _, r in epochs)
    stamps, vectors = bag_io.range_vectors(bag_io.read_range_messages(path), ["A0", "A1", "A2", "A3", "A4", "A5"])
    assert len(vectors) > 0.8 * len(epochs)



def test_a_scaled_site_scales_anchors_obstacles_and_trajectories():
    from uwb_novelty_ekf import simulator

    path = os.path.join(REPO, "cfg", "scenarios", "s5_rectangle_plate_a2.yaml")
    normal, big = simulator.load_scenario(path), simulator.load_scenario(path, scale=5.0)
    for a, b in zip(normal["lab"]["anchors"], big["lab"]["anchors"]):
        assert b["position"][:2] == pytest.approx([5 * v for v in a["position"][:2]])
        assert b["position"][2] == a["position"][2]  # heights kept
    assert big["lab"]["area"] == pytest.approx([5 * v for v in normal["lab"]["area"]])
    assert big["trajectory"]["duration"] == pytest.approx(5 * normal["trajectory"]["duration"])
    assert big["obstacles"][0]["active"] == pytest.approx([5 * t for t in normal["obstacles"][0]["active"]])
    area = lambda o: geometry_area(np.array(o["polygon"]))
    assert area(big["obstacles"][0]) == pytest.approx(5 * area(normal["obstacles"][0]), rel=1e-6)  # width x5


def geometry_area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def _in_odom_frame(gt, t):
    """The true base pose at `t` in the odom frame (which starts at the first pose)."""
    x0, y0, yaw0 = gt[0, 1], gt[0, 2], gt[0, 3]
    dx, dy = np.interp(t, gt[:, 0], gt[:, 1]) - x0, np.interp(t, gt[:, 0], gt[:, 2]) - y0
    c, s = np.cos(yaw0), np.sin(yaw0)
    return c * dx + s * dy, -s * dx + c * dy, np.interp(t, gt[:, 0], np.unwrap(gt[:, 3])) - yaw0


@pytest.mark.parametrize("name", ["s1_line.yaml", "s3_infinite.yaml", "s5_rectangle_plate_a2.yaml",
                                  "train_random_1.yaml"])
def test_odometry_is_the_trajectory_without_errors_and_drifts_realistically_with_them(name):
    s = _scenario(name)
    lab = s["lab"]
    gt = simulator.trajectory(s["trajectory"], lab["area"], lab["robot"], lab["range_model"]["ground_truth_rate"])
    distance = np.sum(np.hypot(np.diff(gt[:, 1]), np.diff(gt[:, 2])))
    perfect = simulator.simulate_odometry(gt, lab, seed=3, errors=False)
    assert np.allclose(np.diff(perfect[:, 0]), 1.0 / lab["odometry"]["rate"])
    x, y, yaw = _in_odom_frame(gt, perfect[:, 0])
    assert np.max(np.hypot(perfect[:, 1] - x, perfect[:, 2] - y)) < 0.02  # integration only
    assert np.max(np.abs(perfect[:, 3] - yaw)) < 1e-6
    # The twist is the pose's increments: v along the heading, w its rate.
    dt = np.diff(perfect[:, 0])
    assert np.allclose(np.diff(perfect[:, 3]) / dt, perfect[1:, 5])
    assert np.allclose(np.hypot(np.diff(perfect[:, 1]), np.diff(perfect[:, 2])) / dt, np.abs(perfect[1:, 4]),
                       atol=1e-3)
    noisy = simulator.simulate_odometry(gt, lab, seed=3)
    assert np.array_equal(noisy, simulator.simulate_odometry(gt, lab, seed=3))
    assert not np.array_equal(noisy, simulator.simulate_odometry(gt, lab, seed=4))
    drift = np.hypot(noisy[-1, 1] - x[-1], noisy[-1, 2] - y[-1]) / distance
    heading = np.degrees(abs(noisy[-1, 3] - yaw[-1]))
    assert 1e-4 < drift < 0.05, drift  # a calibrated differential drive: 0.01-5 % of the distance
    assert heading < 30.0, heading


def test_a_bag_with_odometry_gives_replay_bag_the_robots_heading(tmp_path):
    import subprocess

    import rosbag

    s = _scenario("s3_infinite.yaml")
    s["trajectory"]["duration"] = 30.0
    gt, epochs = simulator.simulate(s)
    odometry = simulator.simulate_odometry(gt, s["lab"], s["seed"])
    path = str(tmp_path / "s3.bag")
    simulator.write_bag(path, gt, epochs, odometry=odometry)
    with rosbag.Bag(path) as bag:
        info = bag.get_type_and_topic_info().topics
        assert info["/odom"].msg_type == "nav_msgs/Odometry" and info["/tf"].msg_type == "tf2_msgs/TFMessage"
        assert info["/odom"].message_count == len(odometry)
        for _, msg, _ in bag.read_messages(topics=["/odom"]):
            assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
        for _, msg, _ in bag.read_messages(topics=["/tf"]):
            assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [("odom", "base_link")]
    from uwb_novelty_ekf import evaluation

    out = str(tmp_path / "est.csv")
    subprocess.run([evaluation.find_tool("replay_bag"), "--bag", path, "--config",
                    os.path.join(REPO, "models", "lab_6_anchors_config.yaml"), "--output", out, "--quiet"], check=True)
    est = np.genfromtxt(out, delimiter=",", names=True)
    known = np.isfinite(est["yaw"])
    assert known.mean() > 0.6  # once the robot has moved enough for the fit
    true_yaw = np.interp(est["stamp"][known] - simulator.BAG_START, gt[:, 0], np.unwrap(gt[:, 3]))
    error = np.degrees(np.abs(np.angle(np.exp(1j * (est["yaw"][known] - true_yaw)))))
    assert np.median(error) < 5.0 and np.max(error) < 20.0, (np.median(error), np.max(error))


def test_anchor_changes_offset_and_move_one_anchor_from_their_time_on():
    from uwb_novelty_ekf import simulator

    path = os.path.join(REPO, "cfg", "scenarios", "drift", "d0_unchanged.yaml")

    def a3(changes):
        s = simulator.load_scenario(path)
        s["trajectory"]["duration"] = 20.0
        s["anchor_changes"] = changes
        _, epochs = simulator.simulate(s)
        return {t: dict(r)["A3"] for t, r in epochs if "A3" in dict(r)}

    base = a3([])
    offset = a3([{"anchor": "A3", "at": 10.0, "offset": 0.4}])
    assert all(offset[t] == base[t] for t in base if t < 10.0 and t in offset)
    shifted = [offset[t] - base[t] for t in base if t >= 10.0 and t in offset]
    assert len(shifted) > 50 and np.allclose(shifted, 0.4, atol=1e-9)
    moved = a3([{"anchor": "A3", "at": 10.0, "move": [0.0, 0.0, 1.0]}])  # 1 m higher: every range longer
    assert all(moved[t] > base[t] for t in base if t >= 10.0 and t in moved)
    with pytest.raises(ValueError, match="unknown anchor"):
        a3([{"anchor": "A9", "at": 1.0, "offset": 0.1}])


def test_the_range_error_field_is_a_seeded_smooth_field_added_to_the_same_draws():
    s = _scenario("s1_line.yaml")
    _, plain = simulator.simulate(s)
    off = copy.deepcopy(s)
    off["lab"]["range_model"]["error_field"] = {"sigma": 0.0, "length_scale": 2.0, "seed": 3}
    assert simulator.simulate(off)[1] == plain  # sigma 0: no field, the same random draws
    on = copy.deepcopy(s)
    on["lab"]["range_model"]["error_field"] = {"sigma": 0.1, "length_scale": 2.0, "seed": 3}
    gt, field_epochs = simulator.simulate(on)
    field = simulator.RangeErrorField(on["lab"]["range_model"]["error_field"], [a["id"] for a in s["lab"]["anchors"]])
    # The ranges are today's plus the field at the tag's place (the other draws unchanged).
    for (t, with_field), (_, without) in zip(field_epochs[::50], plain[::50]):
        xy = [np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])]
        for (anchor, r1), (_, r0) in zip(with_field, without):
            if r0 > 0.01 and r1 > 0.01:
                assert r1 - r0 == pytest.approx(float(field(anchor, xy)), abs=1e-9)
    # Its statistics over a large area: sd sigma, correlated within a fraction of the length
    # scale, not over several; another anchor or another seed gives another field.
    rng = np.random.default_rng(0)
    p = rng.uniform(-50.0, 50.0, size=(4000, 2))
    values = field("A0", p)
    assert np.std(values) == pytest.approx(0.1, rel=0.25)
    near = field("A0", p + [0.4, 0.0])  # 0.2 length scales away
    far = field("A0", p + [6.0, 0.0])  # 3 length scales away
    assert np.corrcoef(values, near)[0, 1] > 0.85
    assert abs(np.corrcoef(values, far)[0, 1]) < 0.2
    assert abs(np.corrcoef(values, field("A1", p))[0, 1]) < 0.2
    other_seed = simulator.RangeErrorField({"sigma": 0.1, "length_scale": 2.0, "seed": 4}, ["A0"])
    assert abs(np.corrcoef(values, other_seed("A0", p))[0, 1]) < 0.2
    with pytest.raises(ValueError, match="length_scale"):
        simulator.RangeErrorField({"sigma": 0.1, "length_scale": 0.0}, ["A0"])
