#!/usr/bin/env python3
"""rostest (stream_faults.test): a driver thread publishes, live, the ranges of a robot
driving a circle as sensor_msgs/Range, one anchor per message with a cycle's six anchors
stamped alike, every 7th message held back 30 ms (it arrives after newer ones, within the
reorder window), and at 50 Hz the robot's wheel odometry on /odo/odom. Faults are injected
in turn: zero and far-future stamps, gaps of 5 and 20 s in the ranges, odometry whose stamp
is stuck at 0 (200,000 messages), and the /cv nodelet unloaded while ranges stream.
Asserts: tf (world -> base of /cv) with stamps that only advance (a tf2 listener would print
no TF_OLD_DATA or TF_REPEATED_DATA) and a tf2 listener that looks it up; no bad stamp on
any output; /odo's heading, once known, never lost by a reorder; after each gap no estimate
of /cv outside its own 99 % ellipse for more than 1 s; the odometry poses held by /odo and
the manager's memory flat under the stuck odometry; the manager alive after the unload."""
import math
import subprocess
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rostest_support import Recorder, Site, wait_for_connection
from sensor_msgs.msg import Range
from tf2_msgs.msg import TFMessage

CENTRE, RADIUS, RATE = np.array([3.0, 1.5]), 1.3, 0.3  # m, m, rad/s: a circle inside the anchors
CHI2_2_99 = 9.21


def truth(t):
    a = RATE * t
    return CENTRE + RADIUS * np.array([math.cos(a), math.sin(a)]), a + math.pi / 2


def manager_rss_kb():
    pid = subprocess.run(["pgrep", "-f", "nodelet manager __name:=manager"], capture_output=True,
                         text=True).stdout.split()
    if not pid:
        return None
    with open("/proc/%s/status" % pid[0]) as f:
        return next(int(l.split()[1]) for l in f if l.startswith("VmRSS"))


class StreamFaults(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        cls.recorder = Recorder()
        cls.lock = cls.recorder.lock
        cls.ranges_on, cls.good_odometry, cls.inject = True, True, []
        cls.estimates = {"cv": [], "odo": []}
        cls.tf_stamps, cls.tf_problems, cls.status = {}, [], {}
        cls.rng = np.random.default_rng(5)
        cls.range_pub = rospy.Publisher("/uwb/range", Range, queue_size=1000)
        cls.odom_pub = rospy.Publisher("/odo/odom", Odometry, queue_size=1000)
        for ns in cls.estimates:
            rospy.Subscriber("/%s/uwb/odometry" % ns, Odometry, cls.on_estimate, ns)
        rospy.Subscriber("/tf", TFMessage, cls.on_tf)
        rospy.Subscriber("/diagnostics", DiagnosticArray, cls.on_diagnostics)
        cls.tf_buffer = tf2_ros.Buffer(rospy.Duration(60))
        cls.tf_listener = tf2_ros.TransformListener(cls.tf_buffer)
        cls.t0 = rospy.Time.now()
        threading.Thread(target=cls.drive, daemon=True).start()

    @classmethod
    def on_estimate(cls, msg, ns):
        with cls.lock:
            cls.estimates[ns].append(msg)

    @classmethod
    def on_tf(cls, msg):
        with cls.lock:
            for t in msg.transforms:
                last = cls.tf_stamps.get(t.child_frame_id)
                if last is not None and t.header.stamp <= last:
                    cls.tf_problems.append((t.child_frame_id, last.to_sec(), t.header.stamp.to_sec()))
                cls.tf_stamps[t.child_frame_id] = t.header.stamp

    @classmethod
    def on_diagnostics(cls, msg):
        with cls.lock:
            for s in msg.status:
                if s.name.endswith("filter"):
                    cls.status[s.name.lstrip("/").split("/")[0]] = {kv.key: kv.value for kv in s.values}

    @classmethod
    def range_message(cls, anchor, p, stamp):
        m = Range()
        m.header.stamp, m.header.frame_id = stamp, anchor[0]
        m.min_range, m.max_range = 0.0, 100.0
        m.range = cls.site.range(anchor, p, cls.rng, 0.02)
        return m

    @classmethod
    def drive(cls):
        """50 Hz: odometry every tick, one range per tick (a cycle of 6 anchors at ~8 Hz),
        the cycle's messages stamped alike; every 7th range message held back 30 ms."""
        rate, k, held = rospy.Rate(50), 0, []
        cycle_stamp, cycle_p = rospy.Time.now(), CENTRE
        while not rospy.is_shutdown():
            now = rospy.Time.now()
            p, yaw = truth((now - cls.t0).to_sec())
            with cls.lock:
                ranges_on, good_odometry, inject = cls.ranges_on, cls.good_odometry, list(cls.inject)
                cls.inject = []
            if good_odometry:
                o = Odometry()
                o.header.stamp, o.header.frame_id, o.child_frame_id = now, "odom", "base_link"
                o.pose.pose.position.x, o.pose.pose.position.y = p[0] - 1.0, p[1] + 2.0  # odom frame shifted
                o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
                cls.odom_pub.publish(o)
            for stamp in inject:  # bad stamps: not to appear anywhere
                cls.range_pub.publish(cls.range_message(cls.site.anchors[0], p, stamp))
            if ranges_on:
                a = k % len(cls.site.anchors)
                if a == 0:  # a cycle measures every anchor at once and sends them one by one
                    cycle_stamp, cycle_p = now, p
                m = cls.range_message(cls.site.anchors[a], cycle_p, cycle_stamp)
                if k % 7 == 3:
                    held.append((now + rospy.Duration(0.03), m))
                else:
                    cls.range_pub.publish(m)
                while held and held[0][0] <= now:
                    cls.range_pub.publish(held.pop(0)[1])
                k += 1
            rate.sleep()

    def diagnostics(self, ns):
        with self.lock:
            return dict(self.status.get(ns, {}))

    def wait_for(self, what, timeout, why):
        deadline = time.time() + timeout
        while not rospy.is_shutdown() and time.time() < deadline:
            if what():
                return
            rospy.sleep(0.2)
        self.fail("timed out after %.0f s waiting for %s; diagnostics %s" % (timeout, why, self.status))

    def estimates_since(self, ns, stamp):
        with self.lock:
            return [m for m in self.estimates[ns] if m.header.stamp >= stamp]

    def outside_longest(self, estimates):
        """The longest stretch (s) of consecutive estimates outside their own 99 % ellipse."""
        longest, since = 0.0, None
        for m in estimates:
            t = m.header.stamp.to_sec()
            e = np.array([m.pose.pose.position.x, m.pose.pose.position.y]) - truth((m.header.stamp - self.t0).to_sec())[0]
            c = m.pose.covariance
            P = np.array([[c[0], c[1]], [c[6], c[7]]])
            outside = float(e @ np.linalg.solve(P, e)) > CHI2_2_99
            since = (since if since is not None else t) if outside else None
            longest = max(longest, 0.0 if since is None else t - since)
        return longest

    def test_stream_faults(self):
        wait_for_connection(self, self.range_pub)
        # The odometry model engages; from then on the heading stays known through the
        # reorders (every 7th message 30 ms late).
        self.wait_for(lambda: self.diagnostics("odo").get("motion (last estimate)") == "odometry", 40.0,
                      "/odo's odometry model")
        known_from = rospy.Time.now()
        late_key = "range messages dropped as stale (later than the reorder window, or strays far behind)"
        late_before = int(self.diagnostics("cv").get(late_key, 0))  # before the rate was known: arrival order
        rospy.sleep(5.0)
        odo = self.estimates_since("odo", known_from)
        self.assertGreater(len(odo), 20)
        self.assertTrue(all(m.pose.covariance[35] < 1e5 for m in odo), "the heading was lost")
        late = int(self.diagnostics("cv").get(late_key, 0)) - late_before
        self.assertEqual(late, 0)  # the 30 ms delays are within the window
        self.assertGreater(float(self.diagnostics("cv").get("reorder window (s)", 0)), 0.03)

        # Zero and far-future stamps: refused, counted, on no output.
        with self.lock:
            type(self).inject = [rospy.Time(0), rospy.Time.now() + rospy.Duration(1000.0)] * 3
        self.wait_for(lambda: int(self.diagnostics("cv").get("refused range messages: zero stamp", 0)) >= 3 and
                      int(self.diagnostics("cv").get(
                          "refused range messages: stamped ahead of ROS time (max_stamp_ahead)", 0)) >= 3,
                      10.0, "the bad stamps counted")
        limit = rospy.Time.now() + rospy.Duration(100.0)
        for ns in self.estimates:
            self.assertFalse([m for m in self.estimates_since(ns, rospy.Time(0))
                              if m.header.stamp.is_zero() or m.header.stamp > limit], ns)

        # Gaps in the ranges (the odometry goes on): after each, /cv is inside its ellipse.
        for gap in (5.0, 20.0):
            with self.lock:
                type(self).ranges_on = False
            rospy.sleep(gap)
            resumed = rospy.Time.now()
            with self.lock:
                type(self).ranges_on = True
            rospy.sleep(6.0)
            after = self.estimates_since("cv", resumed)
            self.assertGreater(len(after), 20, "gap %.0f s" % gap)
            self.assertLessEqual(self.outside_longest(after), 1.0, "gap %.0f s" % gap)

        # tf: stamps only advance (no TF_OLD_DATA / TF_REPEATED_DATA), and a listener has it.
        with self.lock:
            problems = list(self.tf_problems)
        self.assertFalse(problems, "tf re-sent or went back: %s" % problems[:5])
        self.assertTrue(self.tf_buffer.can_transform("map", "cv/base_link", rospy.Time(0), rospy.Duration(2.0)))

        # Odometry stuck at stamp 0: refused, and neither /odo's track nor the memory grows.
        rss_before = manager_rss_kb()
        with self.lock:
            type(self).good_odometry = False
        o = Odometry()
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.pose.pose.orientation.w = 1.0
        sent = 200000
        for i in range(sent):
            o.pose.pose.position.x = 1e-5 * i
            self.odom_pub.publish(o)
            if i % 500 == 0:
                time.sleep(0.002)  # within the subscriber queue's 1000: counted, not dropped on the way
        self.wait_for(lambda: int(self.diagnostics("odo").get("refused odometry: stamp not advancing", 0)) > 0.9 * sent,
                      60.0, "the stuck odometry refused")
        held = int(self.diagnostics("odo").get("odometry poses held", 0))
        self.assertLess(held, 200)
        rss_after = manager_rss_kb()
        if rss_before and rss_after:
            self.assertLess(rss_after - rss_before, 20000, "the manager grew by %d kB" % (rss_after - rss_before))
        rospy.loginfo("stuck odometry: %s refused, %d poses held, manager VmRSS %s -> %s kB",
                      self.diagnostics("odo").get("refused odometry: stamp not advancing"), held, rss_before, rss_after)

        # Unloaded while ranges stream: the manager (and the other nodelet) go on.
        done = subprocess.run(["rosrun", "nodelet", "nodelet", "unload", "/cv/novelty_ekf", "/manager"],
                              capture_output=True, text=True, timeout=30)
        self.assertEqual(done.returncode, 0, done.stderr)
        rospy.sleep(2.0)
        self.assertIsNotNone(manager_rss_kb(), "the manager died on unload")
        n = len(self.estimates_since("odo", rospy.Time(0)))
        rospy.sleep(1.0)
        self.assertGreater(len(self.estimates_since("odo", rospy.Time(0))), n, "/odo stopped after /cv's unload")


if __name__ == "__main__":
    rospy.init_node("check_stream_faults")
    rostest.rosrun("uwb_novelty_ekf", "stream_faults", StreamFaults)
