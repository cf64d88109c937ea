"""The simulated campus (issue 33): hearing radius, buildings that block except near their
edges, routes on the roads, and the other sites' ranges unchanged by any of it."""
import copy
import glob
import math
import os
import subprocess

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import buildings, campus_report, hearing, simulator

SCENARIOS = os.path.join(REPO, "cfg", "scenarios")
CAMPUS = os.path.join(SCENARIOS, "campus")


def _quiet_site():
    """The campus site without noise, multipath, tails, outliers or missing ranges: a
    range is the distance plus the buildings' detour."""
    site = simulator.load_site(os.path.join(CAMPUS, "site.yaml"))
    site["floor_reflection"] = 0.0
    site["range_model"].update(los_sigma=0.0, outlier_rate=0.0)
    for material in site["materials"].values():
        material.update(sigma=0.0, tail_prob=0.0, missing=0.0)
    return site


# A 40 m x 30 m building, 12 m high, centred on the origin; an anchor on its south wall.
BUILDING = simulator.resolve_obstacle({"name": "hall", "material": "building", "shape": "box", "center": [0.0, 0.0],
                                       "size": [40.0, 30.0], "height": 12.0}, {}, [0, 0, 1, 1])
ANCHOR = np.array([-10.0, -15.5, 5.0])


def _measure(model, tag, anchor=ANCHOR, radius=math.inf):
    return model.measure(np.asarray(tag, float), anchor, 0.0, 0.0, radius=radius)


def test_no_range_beyond_the_hearing_radius():
    model = simulator.RangeModel(_quiet_site(), [], np.random.default_rng(0))
    anchor = np.array([0.0, 0.0, 1.5])
    assert all(_measure(model, [10.5, 0.0, 1.5], anchor, radius=10.0) is None for _ in range(50))
    assert _measure(model, [9.5, 0.0, 1.5], anchor, radius=10.0) == pytest.approx(9.5)
    # The site's default and an anchor's own radius.
    site = {"range_model": {"hearing_radius": 120.0}}
    assert hearing.hearing_radius(site, {"id": "A"}) == 120.0
    assert hearing.hearing_radius(site, {"id": "A", "radius": 140.0}) == 140.0
    assert hearing.hearing_radius({"range_model": {}}, {"id": "A"}) == math.inf


def test_no_range_through_the_middle_of_a_building():
    model = simulator.RangeModel(_quiet_site(), [BUILDING], np.random.default_rng(0))
    behind_the_middle = [-5.0, 20.0, 1.5]  # 35 m of detour round a corner, 13 m over the roof
    assert buildings.diffraction_excess(np.array(behind_the_middle), ANCHOR, BUILDING) > 10.0
    assert all(_measure(model, behind_the_middle) is None for _ in range(50))


def test_near_an_edge_the_range_is_longer_by_the_detour_round_it():
    model = simulator.RangeModel(_quiet_site(), [BUILDING], np.random.default_rng(0))
    tag = np.array([-24.0, 17.0, 1.5])  # beyond the building's west wall, the path cut by its south-west corner
    corner = np.array([-20.0, -15.0])
    planar = np.linalg.norm(ANCHOR[:2] - corner) + np.linalg.norm(corner - tag[:2])
    detour = math.hypot(planar, ANCHOR[2] - tag[2]) - np.linalg.norm(ANCHOR - tag)
    assert 1.0 < detour < 8.0  # within the site's max_detour
    r = _measure(model, tag)
    assert r == pytest.approx(np.linalg.norm(ANCHOR - tag) + detour, abs=1e-9)


def test_over_a_low_roof():
    pavilion = simulator.resolve_obstacle({"name": "p", "material": "building", "shape": "box", "center": [0.0, 0.0],
                                           "size": [30.0, 20.0], "height": 4.5}, {}, [0, 0, 1, 1])
    tag, anchor = np.array([0.0, -30.0, 1.5]), np.array([0.0, 30.0, 3.0])
    over = math.hypot(20.0, 3.0) + 20.0 + math.hypot(20.0, 1.5)  # up to the roof's edge, across, down
    assert buildings.diffraction_excess(tag, anchor, pavilion) == pytest.approx(over - np.linalg.norm(anchor - tag))


def _campus(name, duration=None):
    s = simulator.load_scenario(os.path.join(CAMPUS, name))
    if duration:
        s["trajectory"]["duration"] = duration
    return s


def _blocked(s, tag, anchor):
    return [o for o in s["obstacles"] if s["lab"]["materials"][o["material"]]["excess"] == "building"
            and simulator.geometry.path_through_prism(tag, anchor, o["polygon"], o["height"]) > 0.0]


def test_campus_ranges_respect_radius_and_buildings_and_keep_the_draw_order():
    s = _campus("c2_snake.yaml", duration=30.0)
    gt, epochs = simulator.simulate(s)
    open_site = copy.deepcopy(s)
    open_site["obstacles"] = []
    _, open_epochs = simulator.simulate(open_site)
    anchors = {a["id"]: a for a in s["lab"]["anchors"]}
    limit = s["lab"]["materials"]["building"]["max_detour"]
    same, bent = 0, 0
    for (t, ranges), (_, open_ranges) in zip(epochs, open_epochs):
        tag = np.array([np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2]), s["lab"]["tag_height"]])
        open_by_id = dict(open_ranges)
        for a, r in ranges:
            position = np.array(anchors[a]["position"], float)
            assert np.linalg.norm(tag - position) <= hearing.hearing_radius(s["lab"], anchors[a])
            blocking = _blocked(s, tag, position)
            for b in blocking:
                assert buildings.diffraction_excess(tag, position, b) <= limit
            if blocking:
                bent += 1
            else:  # the same draws whether or not another anchor was blocked
                assert r == open_by_id[a]
                same += 1
    assert same > 100 and bent > 20


def test_routes_stay_on_the_roads():
    for path in sorted(glob.glob(os.path.join(CAMPUS, "c*.yaml"))):
        s = simulator.load_scenario(path)
        lab = s["lab"]
        gt = simulator.trajectory(s["trajectory"], lab["area"], lab["robot"], 10.0)
        fixed = [o for o in s["obstacles"] if lab["materials"][o["material"]]["excess"] == "building"]
        assert buildings.clearance(gt[:, 1:3], fixed).min() > 5.0, s["name"]
        speed = np.hypot(gt[:, 4], gt[:, 5])
        assert speed.max() <= s["trajectory"]["speed"] + 0.05 and 2.0 - 0.1 <= speed.mean() <= 7.0, s["name"]
        assert 120.0 <= gt[-1, 0] <= 200.0
    through = _campus("c1_west_loop.yaml")
    through["trajectory"]["waypoints"] = [[15, 15], [285, 285], [15, 285]]  # across the library
    with pytest.raises(ValueError, match="enters a building"):
        simulator.simulate(through)


def test_hearing_statistics():
    epochs = [(0.0, [("A", 1.0), ("B", 2.0)]), (0.1, []), (0.2, [("A", 1.0)]), (0.3, [("A", 1.0), ("B", 2.0),
                                                                                      ("C", 3.0)])]
    stats = hearing.hearing_statistics(epochs, ["A", "B", "C", "D"])
    assert (stats["messages"], stats["silent_epochs"], stats["median_anchors"]) == (3, 1, 2.0)
    assert stats["share"] == {"A": 1.0, "B": 2 / 3, "C": 1 / 3, "D": 0.0}
    assert hearing.median_over_runs([stats, stats]) == 2.0
    assert "median 2" in hearing.hearing_line("run.bag", stats)
    # The other sites hear every anchor: simulate prints nothing new for them.
    for site in ("lab.yaml", "large_site/site.yaml", "persistent_errors/large/site.yaml"):
        assert not hearing.limits_hearing(simulator.load_site(os.path.join(SCENARIOS, site)))
    assert hearing.limits_hearing(simulator.load_site(os.path.join(CAMPUS, "site.yaml")))


def test_replay_counts():
    line = ("replay_bag: 1799 messages, 179.9 s of bag in 0.016 s (11214x real time, 8.92 us per message); mode static; "
            "initialisations 51, resets 0 (time jump) 0 (divergence) 38 (recovery) 12 (gap), 0 ambiguous initial fixes")
    assert campus_report.replay_counts(line) == {"initialisations": 51, "time_jump": 0, "divergence": 0,
                                                 "recovery": 38, "gap": 12}
    assert campus_report.replay_counts("") is None


def _results(path, rows):
    import json
    with open(path, "w") as f:
        json.dump([{"label": bag, "bag": bag + ".bag", "method": method, "replay_summary": "",
                    "metrics": {"rmse_tot": r, "mean_nees": n, "inside_95": p}}
                   for (method, bag), (r, n, p) in rows.items()], f)
    return path


def test_the_campus_report_gives_the_odometry_targets_bound_from_exact_odometry(tmp_path):
    bags = ("campus_1", "campus_2")
    measured = {("static_oracle", b): (300.0, 10.0, 0.7) for b in bags}
    measured.update({("novelty_full", "campus_1"): (200.0, 1.5, 0.95), ("novelty_full", "campus_2"): (300.0, 2.0, 0.93),
                     ("novelty_full_odometry", "campus_1"): (180.0, 1.6, 0.96),
                     ("novelty_full_odometry", "campus_2"): (220.0, 1.8, 0.94)})
    exact = {("novelty_full", "campus_1"): (100.0, 2.0, 0.91), ("novelty_full", "campus_2"): (150.0, 4.0, 0.80),
             ("novelty_full_odometry", "campus_1"): (170.0, 1.5, 0.97), ("novelty_full_odometry", "campus_2"): (210.0, 1.7, 0.95)}
    paths = [_results(str(tmp_path / (name + ".json")), rows)
             for name, rows in (("gt", measured), ("ng", measured), ("exact_gt", exact), ("exact_ng", exact))]
    campus_report.report(*paths, output_dir=str(tmp_path))
    text = open(tmp_path / "campus.md").read()
    # 125 cm against the constant-velocity default's 250 cm: 0.50x; the simulated odometry 0.80x misses 0.6x.
    assert ("| Nov-EKF + exact odometry, odometry noise 0 (trusted fully) | ground truth | 100.0 / 2.00 / 91 % | "
            "150.0 / 4.00 / 80 % | 125.0 / 3.00 / 86 % | 0.50x |") in text
    assert "| Nov-EKF + exact odometry, the calibration's odometry noise | none (self-calibration) |" in text
    assert ("| Nov-EKF + odometry <= 0.6x the constant-velocity default (calibration: ground truth) | 0.80x; with "
            "exact odometry and odometry noise 0 0.50x | **no** |") in text
    # Without the exact-odometry results: the tables as before, no bound.
    campus_report.report(*paths[:2], output_dir=str(tmp_path))
    text = open(tmp_path / "campus.md").read()
    assert "exact odometry" not in text and "| 0.80x | **no** |" in text
    # Exact-odometry results of other runs are refused, and evaluate takes two or four files.
    other = _results(str(tmp_path / "other.json"), {("novelty_full", "campus_9"): (1.0, 2.0, 0.95)})
    with pytest.raises(ValueError, match="the same runs are needed"):
        campus_report.report(paths[0], paths[1], other, paths[3], output_dir=str(tmp_path))
    refused = subprocess.run(["/usr/bin/python3", os.path.join(REPO, "scripts", "evaluate"), "--campus-report"] + paths[:3]
                             + ["--output-dir", str(tmp_path)], capture_output=True, text=True)
    assert refused.returncode == 2 and "takes WITH_GT.json WITHOUT_GT.json" in refused.stderr


# The first ranges of existing scenarios, computed before the campus's terms were added:
# a site without them must simulate exactly as before (repr-exact floats).
BEFORE = {
    "s5_rectangle_plate_a2.yaml": [("A0", 3.767921532330665), ("A1", 2.523334447397658), ("A2", 4.111369551587476),
                                   ("A3", 5.249681697426424), ("A4", 3.8877727363415016), ("A5", 4.861528482175081)],
    "large_site/l4_random_slow.yaml": [("B0", 70.81819356740034), ("B1", 79.75144783050095),
                                       ("B2", 50.679628743160016), ("B3", 23.846326860383382)],
    "persistent_errors/large/p2_infinite_container_b1.yaml": [("B0", 52.433415268700514), ("B1", 49.13906134703398),
                                                              ("B2", 53.01167911552003), ("B3", 50.212735563933386)],
}
BEFORE_SECOND = {"s5_rectangle_plate_a2.yaml": ("A5", 4.92772783452725),
                 "large_site/l4_random_slow.yaml": ("B3", 25.09718064794305),
                 "persistent_errors/large/p2_infinite_container_b1.yaml": ("B3", 50.243310320934924)}


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_existing_scenarios_unchanged(name):
    s = simulator.load_scenario(os.path.join(SCENARIOS, name))
    s["trajectory"]["duration"] = 3.0
    _, epochs = simulator.simulate(s)
    assert epochs[0][1] == BEFORE[name]
    assert epochs[1][1][-1] == BEFORE_SECOND[name]
