#!/usr/bin/env python3
"""rostest (odometry_playback.test): the nodelet with motion_model odometry over a bag with
/odom. Asserts that its estimates equal replay_bag's (--set motion_model=odometry) to
1e-5, that the heading is published with a finite variance once the odometry model is
engaged and is close to the ground truth's direction of motion, that world -> odom ->
base_link (the bag's odom -> base_link) lands on the published pose, and that the
diagnostics report the odometry model."""
import math
import os
import subprocess
import tempfile
import threading
import time
import unittest

import numpy as np
import rosbag
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from tf2_msgs.msg import TFMessage


def yaw_of(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class OdometryPlayback(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()
        self.odom, self.gt, self.status = [], [], {}
        rospy.Subscriber("/odo/uwb/odometry", Odometry, lambda m: self.store(self.odom, m))
        rospy.Subscriber("/ground_truth/pose", PoseStamped, lambda m: self.store(self.gt, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        self.tf_buffer = tf2_ros.Buffer(rospy.Duration(60))
        self.world_to_odom_stamps = set()
        rospy.Subscriber("/tf", TFMessage, self.on_tf)
        with rosbag.Bag(rospy.get_param("~bag")) as bag:
            self.range_stamps = {round(m.header.stamp.to_sec(), 6) for _, m, _ in bag.read_messages(["/uwb/ranges"])}
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)

    def on_tf(self, msg):
        with self.lock:
            self.world_to_odom_stamps.update(t.header.stamp for t in msg.transforms if t.child_frame_id == "odom")

    def store(self, where, msg):
        with self.lock:
            where.append(msg)

    def on_diagnostics(self, msg):
        with self.lock:
            for s in msg.status:
                if s.name.endswith("filter"):
                    self.status = {kv.key: kv.value for kv in s.values}
                    self.status["_message"] = s.message

    def wait_for_bag_end(self):
        # Wall-clock waits: with the bag's simulated clock, ROS time stops with the bag.
        deadline = time.time() + 100.0
        last, quiet_since, tf_checked = -1, time.time(), 0
        started = time.time()
        while not rospy.is_shutdown() and time.time() < deadline:
            time.sleep(0.5)
            with self.lock:
                n = len(self.odom)
                latest = self.odom[-1] if self.odom else None
            # The estimates the nodelet sent world -> odom for (tf once per stamp, and none for an
            # estimate without odometry), of range messages (not the silence timer's predictions).
            if latest is not None and latest.pose.covariance[35] < 0.1 and \
                    round(latest.header.stamp.to_sec(), 6) in self.range_stamps and \
                    latest.header.stamp in self.world_to_odom_stamps and \
                    latest.header.stamp.to_sec() < float(rospy.get_param("~tf_check_until", "inf")) and \
                    sum(m.header.stamp == latest.header.stamp for m in self.odom[-10:]) == 1:
                tf_checked += self.check_tf(latest)
            if n == 0 and time.time() - started > 30.0:
                self.fail("no estimate on /odo/uwb/odometry within 30 s")
            if n != last:
                last, quiet_since = n, time.time()
            elif n > 0 and time.time() - quiet_since > 3.0:
                break
        self.assertGreater(tf_checked, 0, "no world -> odom -> base_link at a published estimate")

    def check_tf(self, odom):
        try:
            wait = 0.0 if rospy.get_param("/use_sim_time", False) else 1.0  # a simulated clock may have stopped
            t = self.tf_buffer.lookup_transform("map", "base_link", odom.header.stamp, rospy.Duration(wait))
        except tf2_ros.TransformException as e:
            rospy.logwarn("no map -> base_link at %.3f: %s", odom.header.stamp.to_sec(), e)
            return 0
        self.assertAlmostEqual(t.transform.translation.x, odom.pose.pose.position.x, delta=1e-3)
        self.assertAlmostEqual(t.transform.translation.y, odom.pose.pose.position.y, delta=1e-3)
        d = yaw_of(t.transform.rotation) - yaw_of(odom.pose.pose.orientation)
        self.assertLess(abs(math.atan2(math.sin(d), math.cos(d))), 1e-3)
        return 1

    def test_playback(self):
        self.wait_for_bag_end()
        with self.lock:
            odom, gt, status = list(self.odom), np.array(sorted(
                (m.header.stamp.to_sec(), m.pose.position.x, m.pose.position.y) for m in self.gt)), dict(self.status)
        self.assertGreater(len(odom), rospy.get_param("~min_estimates", 250))  # the bag has 300 range messages
        # The same filter as replay_bag, reading the bag's /odom.
        tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "replay_bag"],
                                       text=True).strip()
        out = os.path.join(tempfile.mkdtemp(), "replay.csv")
        subprocess.run([tool, "--bag", rospy.get_param("~bag"), "--config", rospy.get_param("~config"),
                        "--set", "motion_model=odometry", "--output", out, "--quiet"], check=True)
        rows = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
        # Rows by stamp, in order: messages that share a stamp (a repeated one) match in turn.
        by_stamp = {}
        for r in rows:
            by_stamp.setdefault(round(float(r["stamp"]), 6), []).append(r)
        matched = with_odometry = 0
        for o in odom:
            refs = by_stamp.get(round(o.header.stamp.to_sec(), 6))
            ref = refs.pop(0) if refs else None  # none: a prediction of the silence timer
            if ref is None or not math.isfinite(ref["x"]):
                continue
            self.assertAlmostEqual(o.pose.pose.position.x, ref["x"], delta=1e-5)
            self.assertAlmostEqual(o.pose.pose.position.y, ref["y"], delta=1e-5)
            if math.isfinite(ref["yaw"]):
                d = yaw_of(o.pose.pose.orientation) - ref["yaw"]
                self.assertLess(abs(math.atan2(math.sin(d), math.cos(d))), 1e-5)
                self.assertAlmostEqual(o.pose.covariance[35], ref["var_yaw"], delta=1e-6 + 1e-4 * ref["var_yaw"])
            matched += 1
            with_odometry += ref["motion"] == "odometry"
        self.assertGreater(matched, rospy.get_param("~min_matched_share", 0.95) * len(odom))
        self.assertGreater(with_odometry, 0.5 * matched)  # the heading was fixed early in the run
        # The heading against the ground truth's direction of motion (the robot drives forward).
        errors = []
        for o in odom[len(odom) // 2:]:
            t = o.header.stamp.to_sec()
            if not (gt[0, 0] + 0.5 < t < gt[-1, 0] - 0.5) or o.pose.covariance[35] > 0.1:
                continue
            dx = np.interp(t + 0.25, gt[:, 0], gt[:, 1]) - np.interp(t - 0.25, gt[:, 0], gt[:, 1])
            dy = np.interp(t + 0.25, gt[:, 0], gt[:, 2]) - np.interp(t - 0.25, gt[:, 0], gt[:, 2])
            if math.hypot(dx, dy) > 0.05:
                d = yaw_of(o.pose.pose.orientation) - math.atan2(dy, dx)
                errors.append(math.atan2(math.sin(d), math.cos(d)))
        self.assertGreater(len(errors), 50)
        rms = math.degrees(math.sqrt(np.mean(np.square(errors))))
        rospy.loginfo("heading rms %.1f deg over %d estimates", rms, len(errors))
        self.assertLess(rms, 10.0)
        self.assertEqual(status.get("motion model"), "odometry")
        self.assertGreater(int(status.get("odometry epochs", "0")), 100)


if __name__ == "__main__":
    rospy.init_node("check_odometry_playback")
    rostest.rosrun("uwb_novelty_ekf", "odometry_playback", OdometryPlayback)
