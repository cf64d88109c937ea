#!/usr/bin/env python3
"""rostest (error_estimates_nodelet.test, error_estimates_node.test): the scenario-5 bag,
played once both filters listen, to /errors (range_error_sigma set) and /plain (every error
key at 0). /errors publishes uwb/error_estimates with each estimate: the six anchors in the
configuration's order, every one estimated with a finite sd no larger than
range_error_sigma after the first seconds, no odometry errors (the bag has no odometry),
the stamps those of its uwb/odometry; its anchors' diagnostics show the range error and
its sd. /plain's topic is connected but stays silent while its estimates flow, and its
diagnostics have no range error."""
import math
import os
import subprocess
import unittest

import rosbag
import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from rostest_support import Recorder, wait_for_connection, wait_until
from uwb_novelty_ekf.msg import ErrorEstimates, NoveltyScores

NAMESPACES = ("errors", "plain")
SETTLE = 3.0  # s of stamps after the first error estimate: every anchor heard, its sd below the prior's


class ErrorEstimatesPlayback(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.sigma = rospy.get_param("~range_error_sigma")
        self.ids = [a["id"] for a in yaml.safe_load(open(rospy.get_param("~config")))["anchors"]]
        self.errors = {ns: [] for ns in NAMESPACES}
        self.odom = {ns: [] for ns in NAMESPACES}
        self.novelty = {ns: [] for ns in NAMESPACES}
        self.anchor_status = {ns: {} for ns in NAMESPACES}  # anchor id -> the last status
        self.subscribers = []
        for ns in NAMESPACES:
            self.subscribers += [
                rospy.Subscriber("/%s/uwb/error_estimates" % ns, ErrorEstimates, self.store_in, self.errors[ns]),
                rospy.Subscriber("/%s/uwb/odometry" % ns, Odometry, self.store_in, self.odom[ns]),
                rospy.Subscriber("/%s/uwb/novelty" % ns, NoveltyScores, self.store_in, self.novelty[ns])]
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)

    def store_in(self, msg, where):
        self.store(where, msg)

    def on_diagnostics(self, msg):
        for s in msg.status:
            ns = s.name.lstrip("/").split("/", 1)[0]
            if ns in NAMESPACES and ": anchor " in s.name:
                with self.lock:
                    self.anchor_status[ns][s.name.split(": anchor ", 1)[1]] = s

    def play(self):
        """Plays the bag once every output topic of both filters is connected (uwb/error_estimates
        is advertised by both, whether or not they publish on it); returns the last range stamp."""
        for sub in self.subscribers:
            wait_for_connection(self, sub, seconds=30.0)
        bag_path = rospy.get_param("~bag")
        with rosbag.Bag(bag_path) as bag:
            stamps = [m.header.stamp for _, m, _ in bag.read_messages(topics=["/uwb/ranges"])]
        subprocess.run(["rosbag", "play", "--quiet", "--rate", "5", bag_path], check=True, timeout=60,
                       env=dict(os.environ, PATH="/usr/bin:" + os.environ.get("PATH", "")))
        return len(stamps), max(stamps)

    def test_error_estimates_with_each_estimate_only_when_modelled(self):
        count, last = self.play()

        def done():  # every message processed, the last one's estimate received
            with self.lock:
                return all(len(self.novelty[ns]) >= count and self.odom[ns] and self.odom[ns][-1].header.stamp == last
                           for ns in NAMESPACES)
        self.assertTrue(wait_until(done, 30.0), "not every message's estimate arrived")
        # The error estimates are published right after the odometry, on their own connection.
        wait_until(lambda: len(self.errors["errors"]) >= len(self.odom["errors"]), 10.0)
        self.assertTrue(wait_until(lambda: all(len(self.anchor_status[ns]) == len(self.ids) for ns in NAMESPACES),
                                   10.0), "no anchor diagnostics")
        with self.lock:
            errors = {ns: list(v) for ns, v in self.errors.items()}
            odom = {ns: list(v) for ns, v in self.odom.items()}
            status = {ns: dict(v) for ns, v in self.anchor_status.items()}
        self.check_published(errors["errors"], odom["errors"])
        # Every key at 0: the topic is connected, the estimates flow, nothing on it.
        self.assertGreater(len(odom["plain"]), 400)
        self.assertEqual(len(errors["plain"]), 0)
        self.check_diagnostics(status)

    def check_published(self, errors, odom):
        self.assertGreater(len(errors), 400)  # the bag has 500 range messages
        # One error estimate with each estimate, at its stamp (compared by hand: unittest's
        # diff of two long lists takes minutes).
        self.assertEqual(len(errors), len(odom))
        different = [(m.header.stamp.to_sec(), o.header.stamp.to_sec()) for m, o in zip(errors, odom)
                     if m.header.stamp != o.header.stamp]
        self.assertFalse(different, "%d stamps differ from the odometry's, the first: %s" % (len(different),
                                                                                               different[:3]))
        first = errors[0].header.stamp.to_sec()
        settled = 0
        for m in errors:
            self.assertEqual(m.header.frame_id, "map")
            self.assertEqual(list(m.anchor_ids), self.ids)
            for field in (m.range_error, m.range_error_sd, m.range_error_estimated):
                self.assertEqual(len(field), len(self.ids))
            self.assertFalse(m.odometry_errors_estimated)
            self.assertTrue(math.isnan(m.distance_scale) and math.isnan(m.heading_drift_sd))
            for e, sd, estimated in zip(m.range_error, m.range_error_sd, m.range_error_estimated):
                if estimated:
                    self.assertTrue(math.isfinite(e) and math.isfinite(sd) and sd > 0.0, (e, sd))
                    self.assertLessEqual(sd, self.sigma * (1 + 1e-9))
            if m.header.stamp.to_sec() - first >= SETTLE:
                settled += 1
                self.assertTrue(all(m.range_error_estimated), m)
                self.assertLess(max(m.range_error_sd), self.sigma, m)  # the ranges told the filter something
        self.assertGreater(settled, 300)
        last = errors[-1]
        rospy.loginfo("last range errors (cm): %s; sds (cm): %s", ["%+.1f" % (100 * e) for e in last.range_error],
                      ["%.1f" % (100 * s) for s in last.range_error_sd])

    def check_diagnostics(self, status):
        for anchor in self.ids:
            values = {kv.key: kv.value for kv in status["errors"][anchor].values}
            self.assertTrue(math.isfinite(float(values["range error (m)"])), values)
            self.assertLess(float(values["range error sd (m)"]), self.sigma)
            self.assertAlmostEqual(float(values["range error 99 % bound (m)"]), 2.576 * self.sigma, places=6)
            plain = {kv.key for kv in status["plain"][anchor].values}
            self.assertNotIn("range error (m)", plain)


if __name__ == "__main__":
    rospy.init_node("check_error_estimates")
    rostest.rosrun("uwb_novelty_ekf", "error_estimates", ErrorEstimatesPlayback)
