#!/usr/bin/env python3
"""rostest: fault suite (see fault_suite.test). A driver thread publishes the ranges of a
robot standing at (2, 1.5) at 20 Hz; the tests silence anchors, inject outliers, and watch
odometry and diagnostics."""
import threading
import unittest

import numpy as np
import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from rostest_support import wait_until
from uwb_novelty_ekf.msg import AnchorRange, NoveltyScores, UwbRanges

TRUTH = np.array([2.0, 1.5])


class Faults(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        cls.anchors = {a["id"]: np.array(a["position"], float) for a in cfg["anchors"]}
        cls.tag_height = cfg["tag_height"]
        cls.lock = threading.Lock()
        cls.silent, cls.running, cls.outlier = set(), True, {}
        cls.odom, cls.loop_odom, cls.gt, cls.status, cls.novelty = [], [], [], {}, []
        cls.rng = np.random.default_rng(3)
        cls.pub = rospy.Publisher("/fault/uwb/ranges", UwbRanges, queue_size=100)
        rospy.Subscriber("/fault/uwb/odometry", Odometry, lambda m: cls.store(cls.odom, m))
        rospy.Subscriber("/fault/uwb/novelty", NoveltyScores, lambda m: cls.store(cls.novelty, m))
        rospy.Subscriber("/loop/uwb/odometry", Odometry, lambda m: cls.store(cls.loop_odom, m))
        rospy.Subscriber("/ground_truth/pose", PoseStamped, lambda m: cls.store(cls.gt, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, cls.on_diagnostics)
        cls.driver = threading.Thread(target=cls.drive, daemon=True)
        cls.driver.start()
        # Started: the nodelet takes the driver's ranges, estimates, and reports its status.
        wait_until(lambda: cls.pub.get_num_connections() > 0 and cls.first_output(), 30.0)

    @classmethod
    def first_output(cls):
        with cls.lock:
            return bool(cls.odom) and "fault/novelty_ekf: filter" in cls.status

    @classmethod
    def store(cls, where, msg):
        with cls.lock:
            where.append(msg)

    @classmethod
    def on_diagnostics(cls, msg):
        with cls.lock:
            for s in msg.status:
                cls.status[s.name.lstrip("/")] = s

    @classmethod
    def drive(cls):
        rate = rospy.Rate(20)
        while not rospy.is_shutdown():
            with cls.lock:
                running, silent, outlier = cls.running, set(cls.silent), dict(cls.outlier)
            if running:
                msg = UwbRanges()
                msg.header.stamp = rospy.Time.now()
                for a, p in cls.anchors.items():
                    if a not in silent:
                        r = np.linalg.norm(np.array([*TRUTH, cls.tag_height]) - p) + 0.14 + cls.rng.normal(0, 0.02)
                        msg.ranges.append(AnchorRange(anchor_id=a, range=float(r + outlier.get(a, 0.0))))
                cls.pub.publish(msg)
            rate.sleep()

    def set_driver(self, **state):
        """Changes what the driver thread publishes (class attributes it reads)."""
        with self.lock:
            for key, value in state.items():
                setattr(type(self), key, value)

    def level(self, name):
        with self.lock:
            s = self.status.get(name)
        return None if s is None else (s.level, s.message)

    def wait_level(self, name, wanted, timeout):
        deadline = rospy.Time.now() + rospy.Duration(timeout)
        while rospy.Time.now() < deadline:
            got = self.level(name)
            if got is not None and got[0] == wanted:
                return (rospy.Time.now() - (deadline - rospy.Duration(timeout))).to_sec()
            rospy.sleep(0.1)
        self.fail("%s did not reach level %d within %.1f s (last: %s)" % (name, wanted, timeout, self.level(name)))

    def error_now(self):
        with self.lock:
            o = self.odom[-1]
        return float(np.hypot(o.pose.pose.position.x - TRUTH[0], o.pose.pose.position.y - TRUTH[1]))

    def test_1_one_anchor_silent_for_10_s(self):
        name = "fault/novelty_ekf: anchor A3"
        self.wait_level(name, DiagnosticStatus.OK, 5)
        self.set_driver(silent={"A3"})
        self.wait_level(name, DiagnosticStatus.WARN, 4)  # anchor_timeout 2 s + a report period
        rospy.sleep(6.0)
        self.assertLess(self.error_now(), 0.1)  # the other five keep it tracking
        self.set_driver(silent=set())
        self.wait_level(name, DiagnosticStatus.OK, 3)

    def test_2_all_anchors_silent_then_back(self):
        name = "fault/novelty_ekf: filter"
        self.wait_level(name, DiagnosticStatus.OK, 5)
        self.set_driver(running=False)
        # The last messages come out of the reorder window (twice the input's interval) and
        # the timer's flush: what follows them are predictions only.
        settle = 0.5
        rospy.sleep(settle)
        with self.lock:
            del self.odom[:]
        t_warn = settle + self.wait_level(name, DiagnosticStatus.WARN, 3)   # input_timeout 1 s
        t_error = self.wait_level(name, DiagnosticStatus.ERROR, 8)  # input_error_timeout 5 s
        # The documented timing: WARN once input_timeout (1 s) has passed, ERROR once
        # input_error_timeout (5 s) has, each at the next report (every 1 s), counted from
        # the last message processed (up to the reorder window, 0.2 s here, after it arrived).
        self.assertGreater(t_warn, 0.9)
        self.assertLess(t_warn, 2.9)
        self.assertGreater(t_warn + t_error, 4.9)
        self.assertLess(t_warn + t_error, 6.9)
        with self.lock:
            predicted = list(self.odom)
        self.assertGreater(len(predicted), 20)  # predictions published while silent
        cov = [o.pose.covariance[0] for o in predicted]
        self.assertGreater(cov[-1], 10 * cov[0])  # and their covariance grows
        self.assertTrue(all(b >= a for a, b in zip(cov, cov[1:])))
        self.set_driver(running=True)
        self.wait_level(name, DiagnosticStatus.OK, 3)
        rospy.sleep(1.0)
        self.assertLess(self.error_now(), 0.1)
        rospy.loginfo("silence: WARN after %.1f s, ERROR after a further %.1f s", t_warn, t_error)

    def test_3_burst_of_gross_outliers(self):
        rospy.sleep(1.0)
        with self.lock:
            del self.odom[:]
            del self.novelty[:]
        self.set_driver(outlier={"A0": 5.0, "A2": 4.0, "A4": 6.0})  # half of the anchors, for 1 s
        rospy.sleep(1.0)
        self.set_driver(outlier={})
        with self.lock:
            novelty = list(self.novelty)
            during = [float(np.hypot(o.pose.pose.position.x - TRUTH[0], o.pose.pose.position.y - TRUTH[1]))
                      for o in self.odom]
        rospy.sleep(3.0)
        rospy.loginfo("outlier burst: max error %.2f m during, %.3f m 3 s after", max(during), self.error_now())
        self.assertGreaterEqual(len(during), 8)  # estimates went on at the driver's 10 Hz
        self.assertTrue(np.all(np.isfinite(during)))
        # Half the anchors off by 4-6 m: the gate (and the Huber weighting) take the burst.
        # (0.06 m seen; the paper's filter, without them, was pulled by 1.1 m.)
        self.assertLess(max(during), 0.15)
        # The corrupted ranges were rejected by the gate or de-weighted (NoveltyScores:
        # used = false, or a variance far above the calibrated floor).
        a0 = [(u, v) for m in novelty for a, u, v in zip(m.anchor_ids, m.used, m.variances) if a == "A0"]
        self.assertGreater(len(a0), 10)
        floor = min(v for m in novelty for v in m.variances)
        self.assertGreater(np.mean([(not u) or v > 10 * floor for u, v in a0]), 0.8)
        self.assertLess(self.error_now(), 0.05)  # recovered: within 2 cm seen, 3 s later
        with self.lock:
            values = {kv.key: kv.value for kv in self.status["fault/novelty_ekf: filter"].values}
        self.assertEqual(values["internal errors"], "0")

    def test_4_looping_bag_resets_and_reinitialises(self):
        name = "loop/novelty_ekf: filter"
        deadline = rospy.Time.now() + rospy.Duration(40)
        values = {}
        while rospy.Time.now() < deadline:
            with self.lock:
                s = self.status.get(name)
                values = {kv.key: kv.value for kv in s.values} if s else {}
            if int(values.get("time jump resets", 0)) >= 1:
                break
            rospy.sleep(0.5)
        self.assertGreaterEqual(int(values.get("time jump resets", 0)), 1)
        self.assertGreaterEqual(int(values.get("initialisations", 0)), 2)
        # Tracking again after the reset: compare with the bag's ground truth.
        with self.lock:
            del self.loop_odom[:]
            del self.gt[:]
        rospy.sleep(4.0)
        with self.lock:
            gt = np.array(sorted((m.header.stamp.to_sec(), m.pose.position.x, m.pose.position.y) for m in self.gt))
            odom = list(self.loop_odom)
        st = np.array([o.header.stamp.to_sec() for o in odom])
        keep = (st > gt[0, 0]) & (st < gt[-1, 0])
        ex = np.array([o.pose.pose.position.x for o in odom])[keep] - np.interp(st[keep], gt[:, 0], gt[:, 1])
        ey = np.array([o.pose.pose.position.y for o in odom])[keep] - np.interp(st[keep], gt[:, 0], gt[:, 2])
        self.assertGreater(keep.sum(), 50)
        self.assertLess(float(np.sqrt(np.mean(ex ** 2 + ey ** 2))), 0.15)


if __name__ == "__main__":
    rospy.init_node("check_faults")
    rostest.rosrun("uwb_novelty_ekf", "fault_suite", Faults)
