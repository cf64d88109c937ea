#!/usr/bin/env python3
"""rostest (stamp_ahead.test): the nodelet and replay_bag process the same perturbed
stream alike. A 10 Hz stream with one message stamped 0.9 s ahead of its time (under
max_stamp_ahead: accepted, held by its stamp until its turn) and one stamped 3 s back
(more than time_jump_reset: a stray, dropped as stale; the stream goes on after it, so it
is no jump back) is published live and written to a bag with the publish times as record
times. Live, every message but the stray gets its NoveltyScores with no stale range, the
filter is never reset, the diagnostics count one stale message; replay_bag gives the same
estimates at the same stamps."""
import math
import os
import subprocess
import tempfile
import threading
import unittest

import numpy as np
import rosbag
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from rostest_support import Recorder, Site, wait_for_connection
from uwb_novelty_ekf.msg import NoveltyScores, UwbRanges

NS = "/ahead"
RATE = 10.0  # Hz
MESSAGES = 80
AHEAD, AHEAD_AT = 0.9, 40  # s, message index
BEHIND, BEHIND_AT = 3.0, 55


class StampAhead(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        self.novelty, self.odom, self.status = [], [], {}
        rospy.Subscriber(NS + "/uwb/novelty", NoveltyScores, lambda m: self.store(self.novelty, m))
        rospy.Subscriber(NS + "/uwb/odometry", Odometry, lambda m: self.store(self.odom, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        self.pub = rospy.Publisher(NS + "/uwb/ranges", UwbRanges, queue_size=100)
        wait_for_connection(self, self.pub)

    def on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.endswith("filter"):
                with self.lock:
                    self.status = {kv.key: kv.value for kv in s.values}

    def wait_for(self, condition, seconds=20.0):
        deadline = rospy.Time.now() + rospy.Duration(seconds)
        while not condition() and rospy.Time.now() < deadline:
            rospy.sleep(0.05)
        return condition()

    def test_live_and_replay_agree_on_a_message_stamped_ahead_and_a_stray_behind(self):
        rng = np.random.default_rng(7)
        sent = []  # (record time, message)
        rate = rospy.Rate(RATE)
        for k in range(MESSAGES):
            t = 0.1 * k
            tag = self.site.centre + 1.0 * np.array([math.cos(0.4 * t), math.sin(0.4 * t)])
            now = rospy.Time.now()
            stamp = now + rospy.Duration(AHEAD if k == AHEAD_AT else -BEHIND if k == BEHIND_AT else 0.0)
            msg = self.site.ranges(tag, stamp, rng=rng, noise=0.02)
            sent.append((now, msg))
            self.pub.publish(msg)
            rate.sleep()
        expected = {m.header.stamp for i, (_, m) in enumerate(sent) if i != BEHIND_AT}
        self.assertTrue(self.wait_for(lambda: expected <= {n.header.stamp for n in self.novelty}),
                        "NoveltyScores missing for %d messages" % len(expected - {n.header.stamp for n in self.novelty}))
        self.assertTrue(self.wait_for(lambda: self.status.get(
            "range messages later than the reorder window (dropped as stale)") == "1"), "stale count %s" % self.status)
        rospy.sleep(0.5)  # the last estimates
        with self.lock:
            novelty, odom, status = list(self.novelty), list(self.odom), dict(self.status)
        self.assertEqual(status.get("time jump resets"), "0")
        self.assertEqual(status.get("gap resets (re-initialised: the prediction too uncertain for one update)"), "0")
        self.assertNotIn(sent[BEHIND_AT][1].header.stamp, {n.header.stamp for n in novelty})
        settled = sent[10][1].header.stamp  # from the initialisation on, every message has a used range
        unused = [n.header.stamp.to_sec() for n in novelty if n.header.stamp >= settled and not any(n.used)]
        self.assertEqual(unused, [], "messages made stale live")

        folder = tempfile.mkdtemp()
        bag_path, out, novelty_out = (os.path.join(folder, f) for f in ("stream.bag", "replay.csv", "novelty.csv"))
        with rosbag.Bag(bag_path, "w") as bag:
            for t, m in sent:
                bag.write("/uwb/ranges", m, t)
        tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "replay_bag"], text=True).strip()
        run = subprocess.run([tool, "--bag", bag_path, "--config", rospy.get_param("~config"), "--model",
                              rospy.get_param("~model"), "--output", out, "--novelty-output", novelty_out],
                             capture_output=True, text=True, check=True)
        self.assertIn("resets 0 (time jump)", run.stderr)
        self.assertIn("1 stale", run.stderr)
        rows = np.genfromtxt(out, delimiter=",", names=True)
        replayed = {round(r["stamp"], 6): (r["x"], r["y"]) for r in rows if math.isfinite(r["x"])}
        live = {round(o.header.stamp.to_sec(), 6): (o.pose.pose.position.x, o.pose.pose.position.y) for o in odom}
        self.assertGreater(len(replayed), MESSAGES - 10)
        self.assertEqual(sorted(live), sorted(replayed), "live and replay estimated at other stamps")
        for s, (x, y) in replayed.items():
            self.assertAlmostEqual(live[s][0], x, delta=1e-5)
            self.assertAlmostEqual(live[s][1], y, delta=1e-5)


if __name__ == "__main__":
    rospy.init_node("check_stamp_ahead")
    rostest.rosrun("uwb_novelty_ekf", "stamp_ahead", StampAhead)
