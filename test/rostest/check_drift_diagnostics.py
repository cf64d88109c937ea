#!/usr/bin/env python3
"""rostest (drift_diagnostics.test): ranges of the lab stream in (stamps 5x faster than
wall time, behind ROS time); from 20 s of stamps on, A3's are 0.4 m longer. Before the
change no anchor is flagged; within 60 s of stamps after it A3's status is WARN with its
name and the size of the change, the filter's status names it, and no other anchor is
flagged."""
import math
import re
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from rostest_support import Recorder, Site, wait_for_connection
from uwb_novelty_ekf.msg import UwbRanges

NS = "drift"
CHANGE = 20.0      # s of stamps
DURATION = 80.0    # s of stamps
SPEEDUP = 5.0      # stamps per second of wall time
OFFSET = 0.4       # m


class DriftDiagnostics(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        self.statuses = []  # (stamp of the last range sent, {name: status})
        self.last_stamp = 0.0
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        self.pub = rospy.Publisher("/%s/uwb/ranges" % NS, UwbRanges, queue_size=1000)
        wait_for_connection(self, self.pub)

    def on_diagnostics(self, msg):
        ours = {s.name.split(": ", 1)[1]: s for s in msg.status if s.name.lstrip("/").startswith(NS + "/")}
        if ours:
            with self.lock:
                self.statuses.append((self.last_stamp, ours))

    def test_a_changed_anchor_is_named(self):
        rng = np.random.default_rng(5)
        start = rospy.Time.now() - rospy.Duration(DURATION + 30.0)
        rate = rospy.Rate(10.0 * SPEEDUP)
        for k in range(int(DURATION * 10)):
            t = 0.1 * k
            tag = self.site.centre + 1.5 * np.array([math.cos(0.2 * t), math.sin(0.31 * t)])
            msg = self.site.ranges(tag, start + rospy.Duration(t), rng=rng, noise=0.03)
            if t >= CHANGE:
                next(r for r in msg.ranges if r.anchor_id == "A3").range += OFFSET
            self.pub.publish(msg)
            with self.lock:
                self.last_stamp = t
            rate.sleep()
        rospy.sleep(1.5)
        with self.lock:
            statuses = list(self.statuses)
        self.assertGreater(len(statuses), 10)
        flagged = lambda s, a: s["anchor " + a].level == DiagnosticStatus.WARN and \
            ("%s: ranges" % a) in s["anchor " + a].message
        before = [s for t, s in statuses if t < CHANGE]
        self.assertTrue(before and not any(flagged(s, a) for s in before for a, _, _ in self.site.anchors))
        first = next((t for t, s in statuses if flagged(s, "A3")), None)
        self.assertIsNotNone(first, "A3 never flagged; last: %s" % statuses[-1][1]["anchor A3"].message)
        print("A3 flagged %.1f s of stamps after the change" % (first - CHANGE))
        self.assertLess(first - CHANGE, 60.0)
        final = statuses[-1][1]
        message = final["anchor A3"].message
        size = float(re.search(r"A3: ranges ([-+0-9.]+) m off the calibration", message).group(1))
        self.assertGreater(size, 0.2, message)
        self.assertLess(size, OFFSET + 0.1, message)
        values = {kv.key: kv.value for kv in final["anchor A3"].values}
        self.assertEqual(values["drift: drifting"], "True")
        self.assertEqual(int(values["drift: alarms"]), 1)
        self.assertIn("A3", final["filter"].message)
        self.assertEqual({kv.key: kv.value for kv in final["filter"].values}["anchors drifting (drift monitor)"], "A3")
        for a, _, _ in self.site.anchors:
            if a != "A3":
                self.assertFalse(any(flagged(s, a) for _, s in statuses), a + " flagged")


if __name__ == "__main__":
    rospy.init_node("check_drift_diagnostics")
    rostest.rosrun("uwb_novelty_ekf", "drift_diagnostics", DriftDiagnostics)
