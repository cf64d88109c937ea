#!/usr/bin/env python3
"""rostest: two filters (novelty_full in /full, static in /static) run over the scenario-5
bag; asserts accuracy against /ground_truth/pose, that novelty_full beats static, and that
novelty scores, markers and tf are consistent with the odometry."""
import math
import os
import subprocess
import tempfile
import threading
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from visualization_msgs.msg import MarkerArray

from uwb_novelty_ekf.msg import NoveltyScores

RMSE_TOLERANCE = 0.15  # m, novelty_full on scenario 5 (replay_bag gives ~0.06 m)


class BagPlayback(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()
        self.odom = {"full": [], "static": []}
        self.gt, self.novelty, self.markers = [], [], []
        for ns in self.odom:
            rospy.Subscriber("/%s/uwb/odometry" % ns, Odometry, self.on_odom, ns)
        rospy.Subscriber("/ground_truth/pose", PoseStamped, self.on_gt)
        rospy.Subscriber("/full/uwb/novelty", NoveltyScores, lambda m: self.store(self.novelty, m))
        rospy.Subscriber("/full/uwb/novelty_markers", MarkerArray, lambda m: self.store(self.markers, m))
        self.tf_buffer = tf2_ros.Buffer(rospy.Duration(30))
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)

    def store(self, where, msg):
        with self.lock:
            where.append(msg)

    def on_odom(self, msg, ns):
        with self.lock:
            self.odom[ns].append(msg)

    def on_gt(self, msg):
        with self.lock:
            self.gt.append((msg.header.stamp.to_sec(), msg.pose.position.x, msg.pose.position.y))

    def wait_for_bag_end(self):
        deadline = rospy.Time.now() + rospy.Duration(100)
        last_count, quiet_since = -1, rospy.Time.now()
        tf_checked = False
        while not rospy.is_shutdown() and rospy.Time.now() < deadline:
            rospy.sleep(0.5)
            with self.lock:
                n = len(self.gt)
                last_odom = self.odom["full"][-1] if self.odom["full"] else None
            if last_odom is not None and not tf_checked:
                self.check_tf(last_odom)
                tf_checked = True
            if n != last_count:
                last_count, quiet_since = n, rospy.Time.now()
            elif n > 0 and (rospy.Time.now() - quiet_since).to_sec() > 3.0:
                break
        self.assertTrue(tf_checked, "no odometry received")

    def check_tf(self, odom):
        t = self.tf_buffer.lookup_transform("map", "full/base_link", odom.header.stamp, rospy.Duration(2.0))
        self.assertAlmostEqual(t.transform.translation.x, odom.pose.pose.position.x, delta=1e-6)
        self.assertAlmostEqual(t.transform.translation.y, odom.pose.pose.position.y, delta=1e-6)

    def rmse(self, odoms, gt):
        st = np.array([o.header.stamp.to_sec() for o in odoms])
        inside = (st >= gt[0, 0]) & (st <= gt[-1, 0])
        x = np.array([o.pose.pose.position.x for o in odoms])[inside]
        y = np.array([o.pose.pose.position.y for o in odoms])[inside]
        gx, gy = np.interp(st[inside], gt[:, 0], gt[:, 1]), np.interp(st[inside], gt[:, 0], gt[:, 2])
        return float(np.sqrt(np.mean((x - gx) ** 2 + (y - gy) ** 2))), int(inside.sum())

    def test_playback(self):
        self.wait_for_bag_end()
        with self.lock:
            gt = np.array(sorted(self.gt))
            full, static = list(self.odom["full"]), list(self.odom["static"])
            novelty, markers = list(self.novelty), list(self.markers)
        self.assertGreater(len(gt), 1000)
        rmse_full, n_full = self.rmse(full, gt)
        rmse_static, n_static = self.rmse(static, gt)
        rospy.loginfo("RMSE novelty_full %.3f m (%d), static %.3f m (%d)", rmse_full, n_full, rmse_static, n_static)
        self.assertGreater(n_full, 400)  # the bag has 500 range messages
        self.assertLess(rmse_full, RMSE_TOLERANCE)
        self.assertLess(rmse_full, rmse_static)
        for o in full:
            self.assertEqual(o.header.frame_id, "map")
            self.assertEqual(o.child_frame_id, "full/base_link")
            cov = np.array(o.pose.covariance).reshape(6, 6)
            self.assertTrue(np.all(np.isfinite(cov)) and cov[0, 0] > 0 and cov[1, 1] > 0)
            self.assertGreaterEqual(cov[5, 5], 1e5)  # unobserved yaw
            self.assertTrue(math.isfinite(o.twist.twist.linear.x))
        # One NoveltyScores per range message, with consistent arrays.
        self.assertGreaterEqual(len(novelty), n_full)
        plate = []
        for m in novelty:
            n = len(m.anchor_ids)
            for field in (m.ranges, m.reconstructed, m.scores, m.variances, m.biases, m.used):
                self.assertEqual(len(field), n)
            t = m.header.stamp.to_sec() - gt[0, 0]
            for a, s in zip(m.anchor_ids, m.scores):
                if math.isfinite(s):
                    plate.append((a, 15.0 <= t < 40.0, s))
        # The plate in front of A2 (15-40 s) raises A2's novelty.
        a2_plate = np.mean([s for a, w, s in plate if a == "A2" and w])
        a2_free = np.mean([s for a, w, s in plate if a == "A2" and not w])
        self.assertGreater(a2_plate, a2_free)
        # Markers: anchors, labels, rays, covariance ellipse, trail.
        self.assertGreater(len(markers), 10)
        namespaces = {mk.ns for mk in markers[-1].markers}
        self.assertTrue({"anchors", "labels", "rays", "rejected_rays", "covariance", "heading", "heading_uncertainty",
                         "trail"} <= namespaces)
        # The bag has no odometry: no heading, so its markers are deletions, not stale arrows.
        self.assertTrue(all(mk.action == mk.DELETE for mk in markers[-1].markers
                            if mk.ns in ("heading", "heading_uncertainty")))
        spheres = [mk for mk in markers[-1].markers if mk.ns == "anchors"]
        self.assertEqual(len(spheres), 6)
        self.check_same_filter_as_replay_bag(full)

    def check_same_filter_as_replay_bag(self, full):
        """The live filter and replay_bag run the same C++ pipeline: same estimates."""
        tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "replay_bag"], text=True).strip()
        out = os.path.join(tempfile.mkdtemp(), "replay.csv")
        subprocess.run([tool, "--bag", rospy.get_param("~bag"), "--config", rospy.get_param("~config"), "--model",
                        rospy.get_param("~model"), "--output", out, "--quiet"], check=True)
        rows = np.genfromtxt(out, delimiter=",", names=True)
        by_stamp = {round(r["stamp"], 6): (r["x"], r["y"]) for r in rows}
        matched = 0
        for o in full:
            ref = by_stamp.get(round(o.header.stamp.to_sec(), 6))
            if ref is not None and math.isfinite(ref[0]):
                self.assertAlmostEqual(o.pose.pose.position.x, ref[0], delta=1e-5)
                self.assertAlmostEqual(o.pose.pose.position.y, ref[1], delta=1e-5)
                matched += 1
        self.assertGreater(matched, 0.95 * len(full))


if __name__ == "__main__":
    rospy.init_node("check_bag_playback")
    rostest.rosrun("uwb_novelty_ekf", "bag_playback", BagPlayback)
