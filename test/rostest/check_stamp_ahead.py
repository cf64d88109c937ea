#!/usr/bin/env python3
"""rostest (stamp_ahead.test): the nodelet and replay_bag process the same perturbed
stream alike. A 10 Hz stream with one message stamped 0.9 s ahead of its time (under
max_stamp_ahead: accepted, held by its stamp until its turn) and one stamped 3 s back
(more than time_jump_reset: a stray, dropped as stale; the stream goes on after it, so it
is no jump back) is published live to two nodelets, one with the derived reorder window
and one with a fixed window shorter than the input's period, and written to a bag with the
publish times as record times. Live, every message but the stray gets its NoveltyScores
with a used range, the filter is never reset, the diagnostics count one stale message;
replay_bag with the same settings gives the same estimates at the same stamps."""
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

from rostest_support import Site, wait_for_connection
from uwb_novelty_ekf.msg import NoveltyScores, UwbRanges

FILTERS = {"ahead": {}, "ahead_short": {"reorder_window": "0.05"}}  # namespace: settings (replay_bag --set)
RATE = 10.0  # Hz
MESSAGES = 80
AHEAD, AHEAD_AT = 0.9, 40  # s, message index
BEHIND, BEHIND_AT = 3.0, 55
STALE_KEY = "range messages dropped as stale (later than the reorder window, or strays far behind)"


class StampAhead(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()
        self.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        self.novelty = {ns: [] for ns in FILTERS}
        self.odom = {ns: [] for ns in FILTERS}
        self.status = {}
        self.pubs = []
        for ns in FILTERS:
            rospy.Subscriber("/%s/uwb/novelty" % ns, NoveltyScores, self.store, (self.novelty[ns],))
            rospy.Subscriber("/%s/uwb/odometry" % ns, Odometry, self.store, (self.odom[ns],))
            self.pubs.append(rospy.Publisher("/%s/uwb/ranges" % ns, UwbRanges, queue_size=100))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        for pub in self.pubs:
            wait_for_connection(self, pub)

    def store(self, msg, args):
        with self.lock:
            args[0].append(msg)

    def on_diagnostics(self, msg):
        with self.lock:
            for s in msg.status:
                if s.name.endswith("filter"):
                    self.status[s.name.lstrip("/").split("/")[0]] = {kv.key: kv.value for kv in s.values}

    def wait_for(self, condition, seconds=20.0):
        deadline = rospy.Time.now() + rospy.Duration(seconds)
        while not condition() and rospy.Time.now() < deadline:
            rospy.sleep(0.05)
        return condition()

    def replay(self, bag_path, settings, folder):
        tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "replay_bag"], text=True).strip()
        out = os.path.join(folder, "replay_%d.csv" % len(settings))
        cmd = [tool, "--bag", bag_path, "--config", rospy.get_param("~config"), "--model", rospy.get_param("~model"),
               "--output", out]
        for key, value in settings.items():
            cmd += ["--set", "%s=%s" % (key, value)]
        run = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows = np.genfromtxt(out, delimiter=",", names=True)
        return run.stderr, {round(r["stamp"], 6): (r["x"], r["y"]) for r in rows if math.isfinite(r["x"])}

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
            for pub in self.pubs:
                pub.publish(msg)
            rate.sleep()
        folder = tempfile.mkdtemp()
        bag_path = os.path.join(folder, "stream.bag")
        with rosbag.Bag(bag_path, "w") as bag:
            for t, m in sent:
                bag.write("/uwb/ranges", m, t)
        expected = {m.header.stamp for i, (_, m) in enumerate(sent) if i != BEHIND_AT}
        settled = sent[10][1].header.stamp  # from the initialisation on, every message has a used range
        for ns, settings in FILTERS.items():
            scored = lambda: {n.header.stamp for n in self.novelty[ns]}
            self.assertTrue(self.wait_for(lambda: expected <= scored()),
                            "%s: NoveltyScores missing for %d messages" % (ns, len(expected - scored())))
            self.assertTrue(self.wait_for(lambda: self.status.get(ns, {}).get(STALE_KEY) == "1"),
                            "%s: stale count %s" % (ns, self.status.get(ns)))
            rospy.sleep(0.5)  # the last estimates
            with self.lock:
                novelty, odom, status = list(self.novelty[ns]), list(self.odom[ns]), dict(self.status[ns])
            self.assertEqual(status.get("time jump resets"), "0", ns)
            self.assertEqual(status.get("gap resets (re-initialised: the prediction too uncertain for one update)"),
                             "0")
            self.assertNotIn(sent[BEHIND_AT][1].header.stamp, {n.header.stamp for n in novelty})
            unused = [n.header.stamp.to_sec() for n in novelty if n.header.stamp >= settled and not any(n.used)]
            self.assertEqual(unused, [], "%s: messages made stale live" % ns)
            summary, replayed = self.replay(bag_path, settings, folder)
            self.assertIn("resets 0 (time jump)", summary)
            self.assertIn("1 stale", summary)
            # After the stream, the silence timer publishes predictions: not the messages'.
            last = max(m.header.stamp for _, m in sent)
            live = {round(o.header.stamp.to_sec(), 6): (o.pose.pose.position.x, o.pose.pose.position.y)
                    for o in odom if o.header.stamp <= last}
            self.assertGreater(len(replayed), MESSAGES - 10)
            self.assertEqual(sorted(live), sorted(replayed), "%s: live and replay estimated at other stamps" % ns)
            for s, (x, y) in replayed.items():
                self.assertAlmostEqual(live[s][0], x, delta=1e-5)
                self.assertAlmostEqual(live[s][1], y, delta=1e-5)


if __name__ == "__main__":
    rospy.init_node("check_stamp_ahead")
    rostest.rosrun("uwb_novelty_ekf", "stamp_ahead", StampAhead)
