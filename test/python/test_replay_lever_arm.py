"""replay_bag with the robot's odometry in the bag: the heading turns tag_offset (the lever
arm) as in the nodelet (the same BaseFrameEstimator); without odometry, the estimate is the
tag's."""
import math
import os
import subprocess

import numpy as np
import pytest

from conftest import REPO

rosbag = pytest.importorskip("rosbag")
rospy = pytest.importorskip("rospy")

ARM = np.array([0.3, 0.0])
ODOM_YAW, ODOM_ORIGIN = -1.1, np.array([3.0, 2.0])  # the odom frame in the map
RADIUS, SPEED = 1.2, 0.4
CONFIG = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")


def rot(yaw, v):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def truth(t, centre):
    a = SPEED / RADIUS * t
    base = centre + RADIUS * np.array([math.sin(a), -math.cos(a)])
    return base, a


@pytest.fixture(scope="module")
def robot_bag(tmp_path_factory):
    import yaml
    from nav_msgs.msg import Odometry

    from uwb_novelty_ekf.datasets import _ranges_msg

    cfg = yaml.safe_load(open(CONFIG))
    sidecar = yaml.safe_load(open(os.path.join(REPO, "models", "lab_6_anchors.yaml")))
    anchors = [(a["id"], np.array(a["position"], float), b)
               for a, b in zip(cfg["anchors"], sidecar["calibration"]["anchor_bias"])]
    centre = np.mean([p[:2] for _, p, _ in anchors], axis=0)
    rng = np.random.default_rng(4)
    path = str(tmp_path_factory.mktemp("arm") / "robot.bag")
    t0 = 100.0
    with rosbag.Bag(path, "w") as bag:
        for i in range(0, 40 * 50):  # 40 s: odometry at 50 Hz, ranges at 10 Hz
            t = i / 50.0
            base, yaw = truth(t, centre)
            stamp = rospy.Time.from_sec(t0 + t)
            o = Odometry()
            o.header.stamp = stamp
            o.header.frame_id, o.child_frame_id = "odom", "base_link"
            o.pose.pose.position.x, o.pose.pose.position.y = rot(-ODOM_YAW, base - ODOM_ORIGIN)
            o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin((yaw - ODOM_YAW) / 2), math.cos((yaw - ODOM_YAW) / 2)
            bag.write("/odom", o, t=stamp)
            if i % 5 == 0:
                tag = base + rot(yaw, ARM)
                pairs = [(a, np.linalg.norm(np.array([tag[0], tag[1], cfg["tag_height"]]) - p) + b + rng.normal(0, 0.02))
                         for a, p, b in anchors]
                bag.write("/uwb/ranges", _ranges_msg(t0 + t, pairs), t=stamp)
    return path, centre, t0


def replay(bag, out, *extra):
    from uwb_novelty_ekf.evaluation import find_tool

    subprocess.run([find_tool("replay_bag"), "--bag", bag, "--config", CONFIG, "--output", out, "--quiet",
                    "--set", "tag_offset=[0.3, 0.0]", *extra], check=True)
    return np.genfromtxt(out, delimiter=",", names=True)


def test_the_bags_odometry_turns_the_lever_arm(robot_bag, tmp_path):
    bag, centre, t0 = robot_bag
    d = replay(bag, str(tmp_path / "arm.csv"))
    late = d[d["stamp"] > t0 + 30.0]
    base = np.array([truth(s - t0, centre)[0] for s in late["stamp"]])
    yaw = np.array([truth(s - t0, centre)[1] for s in late["stamp"]])
    err = np.hypot(late["x"] - base[:, 0], late["y"] - base[:, 1])
    assert np.isfinite(late["yaw"]).all(), "the heading stayed unknown"
    assert np.max(np.abs(np.angle(np.exp(1j * (late["yaw"] - yaw))))) < 0.05
    assert np.max(err) < 0.05, np.max(err)
    # Without the odometry the heading is unknown and the estimate is the tag's, 0.3 m off.
    n = replay(bag, str(tmp_path / "no_odom.csv"), "--no-odom")
    late = n[n["stamp"] > t0 + 30.0]
    assert np.isnan(late["yaw"]).all()
    err = np.hypot(late["x"] - base[:, 0], late["y"] - base[:, 1])
    assert np.median(err) > 0.25
