#!/usr/bin/env python3
"""rostest: bad input published live to a real nodelet, then a mode change by
dynamic_reconfigure. See live_input.test."""
import math
import os
import threading
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospkg
import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from rostest_support import wait_for_connection
from uwb_novelty_ekf.msg import AnchorRange, NoveltyScores, UwbRanges

NS = "/live"


class LiveInput(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        cls.anchors = {a["id"]: np.array(a["position"], float) for a in cfg["anchors"]}
        cls.tag_height = cfg["tag_height"]

    def setUp(self):
        self.lock = threading.Lock()
        self.odom, self.novelty, self.filter_status = [], [], None
        self.pub = rospy.Publisher(NS + "/uwb/ranges", UwbRanges, queue_size=100)
        rospy.Subscriber(NS + "/uwb/odometry", Odometry, lambda m: self.store(self.odom, m))
        rospy.Subscriber(NS + "/uwb/novelty", NoveltyScores, lambda m: self.store(self.novelty, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        wait_for_connection(self, self.pub)

    def store(self, where, msg):
        with self.lock:
            where.append(msg)

    def on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.endswith(": filter") and s.name.lstrip("/").startswith("live/"):
                with self.lock:
                    self.filter_status = {kv.key: kv.value for kv in s.values}

    def ranges_at(self, x, y, stamp, **replace):
        msg = UwbRanges()
        msg.header.stamp = stamp
        msg.header.frame_id = "uwb_tag"
        for a, p in self.anchors.items():
            r = float(np.linalg.norm(np.array([x, y, self.tag_height]) - p)) + 0.14
            msg.ranges.append(AnchorRange(anchor_id=a, range=replace.get(a, r)))
        return msg

    def send(self, msg, pause=0.05):
        self.pub.publish(msg)
        rospy.sleep(pause)

    def good(self, seconds, t0, clock_offset=0.0):
        end = rospy.Time.now() + rospy.Duration(seconds)
        while rospy.Time.now() < end:
            self.send(self.ranges_at(2.0, 1.5, rospy.Time.now() - rospy.Duration(clock_offset)))

    def wait_status(self, key, minimum, timeout=5.0):
        deadline = rospy.Time.now() + rospy.Duration(timeout)
        while rospy.Time.now() < deadline:
            with self.lock:
                v = (self.filter_status or {}).get(key)
            if v is not None and float(v) >= minimum:
                return float(v)
            rospy.sleep(0.2)
        self.fail("diagnostics '%s' did not reach %s (last: %s)" % (key, minimum, v))

    def test_bad_input_then_reconfigure(self):
        self.good(2.0, 0)
        now = rospy.Time.now()
        bad = [
            self.ranges_at(2.0, 1.5, now, A0=float("nan")),
            self.ranges_at(2.0, 1.5, now + rospy.Duration(0.01), A1=-3.0),
            self.ranges_at(2.0, 1.5, now + rospy.Duration(0.02), A2=float("inf")),
            UwbRanges(header=self.ranges_at(0, 0, now + rospy.Duration(0.03)).header),  # empty
        ]
        unknown = self.ranges_at(2.0, 1.5, now + rospy.Duration(0.04))
        unknown.ranges.append(AnchorRange(anchor_id="Z9", range=3.0))
        duplicate = self.ranges_at(2.0, 1.5, now + rospy.Duration(0.05))
        duplicate.ranges.append(duplicate.ranges[0])
        stale = self.ranges_at(2.0, 1.5, now - rospy.Duration(0.5))
        for m in bad + [unknown, duplicate, stale]:
            self.send(m)
        # A backwards time jump by 100 s (a restarted clock): reset and re-initialise.
        self.good(2.0, 0, clock_offset=100.0)
        for key in ("rejected non_finite", "rejected non_positive", "rejected unknown_anchor", "empty messages",
                    "rejected duplicate_anchor", "stale messages", "time jump resets"):
            self.wait_status(key, 1)
        self.assertEqual(float(self.filter_status["internal errors"]), 0.0)
        self.assertGreaterEqual(float(self.filter_status["initialisations"]), 2)
        with self.lock:
            odom = list(self.odom)
        self.assertGreater(len(odom), 40)
        for o in odom:
            self.assertTrue(all(math.isfinite(v) for v in (o.pose.pose.position.x, o.pose.pose.position.y,
                                                           o.pose.covariance[0], o.pose.covariance[7])))
        self.assertAlmostEqual(odom[-1].pose.pose.position.x, 2.0, delta=0.1)
        self.assertAlmostEqual(odom[-1].pose.pose.position.y, 1.5, delta=0.1)

        # dynamic_reconfigure: static mode takes effect from the next message.
        client = dynamic_reconfigure.client.Client(NS + "/novelty_ekf", timeout=10)
        # The server starts from the values in force: the model's site calibration.
        doc = yaml.safe_load(open(os.path.join(rospkg.RosPack().get_path("uwb_novelty_ekf"), "models",
                                               "lab_6_anchors.yaml")))
        sidecar = doc["calibration"]
        in_force = client.get_configuration()
        self.assertAlmostEqual(in_force["score_saturation"], sidecar["score_saturation"], places=6)
        self.assertAlmostEqual(in_force["variance_min"], sidecar["variance_min"], places=6)
        anchor_bias = dict(zip(doc["anchor_ids"], sidecar["anchor_bias"]))
        client.update_configuration({"mode": "static", "static_variance": 0.02, "robust_threshold": 0.0})
        with self.lock:
            del self.novelty[:]
        self.good(1.0, 0, clock_offset=100.0)
        with self.lock:
            after = list(self.novelty)
        self.assertGreater(len(after), 5)
        for m in after[1:]:
            self.assertTrue(all(v == 0.02 for v in m.variances), m.variances)
            # static_bias 0 plus each anchor's calibrated range bias
            for a, b in zip(m.anchor_ids, m.biases):
                self.assertAlmostEqual(b, anchor_bias[a], places=6)
            self.assertTrue(all(math.isnan(s) for s in m.scores))
        client.update_configuration({"mode": "novelty_full"})
        with self.lock:
            del self.novelty[:]
        self.good(1.0, 0, clock_offset=100.0)
        with self.lock:
            back = list(self.novelty)
        self.assertTrue(all(math.isfinite(s) for s in back[-1].scores))
        self.assertTrue(any(b > 0.1 for b in back[-1].biases))
        # An invalid request is refused and reported back unchanged.
        result = client.update_configuration({"score_saturation": 0.001})
        self.assertAlmostEqual(result["score_saturation"], sidecar["score_saturation"], places=6)


if __name__ == "__main__":
    rospy.init_node("check_live_input")
    rostest.rosrun("uwb_novelty_ekf", "live_input", LiveInput)
