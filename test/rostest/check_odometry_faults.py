#!/usr/bin/env python3
"""rostest (odometry_faults.test): live, a driver thread publishes at 10 Hz the ranges of
a robot driving a circle and at 50 Hz its (perfect) wheel odometry in an odom frame turned
by 0.5 rad. The filter runs with motion_model odometry. Odometry is dropped for 5 s: the
filter keeps publishing with the constant-velocity prediction, the diagnostics say so,
and when odometry returns the odometry model takes over again."""
import math
import threading
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rostest_support import Recorder, Site

from uwb_novelty_ekf.msg import UwbRanges


# A circle wide enough for the heading fit (alignment_min_spread: 1 m rms about its centre).
CENTRE, RADIUS, RATE = np.array([3.0, 1.5]), 1.3, 0.3  # m, m, rad/s
ODOM_YAW, ODOM_ORIGIN = 0.5, np.array([1.0, -2.0])    # the odom frame in the world


def truth(t):
    a = RATE * t
    p = CENTRE + RADIUS * np.array([math.cos(a), math.sin(a)])
    return p, a + math.pi / 2  # facing along the circle (counter-clockwise)


class OdometryFaults(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        # Nominal ranges of the shipped model's site: its calibrated antenna delays included.
        cls.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        cls.recorder = Recorder()
        cls.lock = cls.recorder.lock
        cls.odometry_on, cls.estimates, cls.status = True, [], None
        cls.rng = np.random.default_rng(7)
        cls.ranges_pub = rospy.Publisher("/odo/uwb/ranges", UwbRanges, queue_size=100)
        cls.odom_pub = rospy.Publisher("/odo/wheel_odom", Odometry, queue_size=100)  # the launch's odom_topic
        rospy.Subscriber("/odo/uwb/odometry", Odometry, lambda m: cls.recorder.store(cls.estimates, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, cls.on_diagnostics)
        cls.t0 = rospy.Time.now()
        threading.Thread(target=cls.drive, daemon=True).start()

    @classmethod
    def on_diagnostics(cls, msg):
        with cls.lock:
            for s in msg.status:
                if "odo/" in s.name and s.name.endswith("filter"):
                    cls.status = s

    @classmethod
    def drive(cls):
        rate, k = rospy.Rate(50), 0
        while not rospy.is_shutdown():
            now = rospy.Time.now()
            t = (now - cls.t0).to_sec()
            p, yaw = truth(t)
            with cls.lock:
                odometry_on = cls.odometry_on
            if odometry_on:
                c, s = math.cos(-ODOM_YAW), math.sin(-ODOM_YAW)
                d = p - ODOM_ORIGIN
                o = Odometry()
                o.header.stamp, o.header.frame_id, o.child_frame_id = now, "odom", "base_link"
                o.pose.pose.position.x, o.pose.pose.position.y = c * d[0] - s * d[1], s * d[0] + c * d[1]
                oyaw = yaw - ODOM_YAW
                o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin(oyaw / 2), math.cos(oyaw / 2)
                cls.odom_pub.publish(o)
            if k % 5 == 0:
                cls.ranges_pub.publish(cls.site.ranges(p, now, frame_id="base_link", rng=cls.rng, noise=0.02))
            k += 1
            rate.sleep()

    def status_values(self):
        with self.lock:
            s = self.status
        return (s.level, s.message, {kv.key: kv.value for kv in s.values}) if s else (None, "", {})

    def wait_for(self, what, timeout):
        deadline = rospy.Time.now() + rospy.Duration(timeout)
        while not rospy.is_shutdown() and rospy.Time.now() < deadline:
            level, message, values = self.status_values()
            if what(level, message, values):
                return level, message, values
            rospy.sleep(0.2)
        self.fail("timed out after %.0f s; last diagnostics: %s %s" % (timeout, message, values))

    def recent_error(self, seconds):
        with self.lock:
            recent = [m for m in self.estimates if (rospy.Time.now() - m.header.stamp).to_sec() < seconds]
        self.assertGreater(len(recent), 5 * seconds)
        errors = [np.linalg.norm(np.array([m.pose.pose.position.x, m.pose.pose.position.y])
                                 - truth((m.header.stamp - self.t0).to_sec())[0]) for m in recent]
        return max(errors), recent

    def test_odometry_dropped_for_five_seconds(self):
        # Engaged: the ranges fixed the heading within the first metres of the circle.
        self.wait_for(lambda l, m, v: v.get("motion (last estimate)") == "odometry", 30.0)
        rospy.sleep(3.0)
        worst, recent = self.recent_error(2.0)
        self.assertLess(worst, 0.15)
        self.assertLess(recent[-1].pose.covariance[35], 0.05)  # the heading is known
        with self.lock:
            type(self).odometry_on = False  # the driver thread reads the class attribute
        dropped_at = rospy.Time.now()
        level, message, values = self.wait_for(
            lambda l, m, v: v.get("motion (last estimate)") == "constant_velocity", 3.0)
        self.wait_for(lambda l, m, v: l == DiagnosticStatus.WARN and "no odometry" in m, 3.0)
        rospy.sleep(max(0.0, 5.0 - (rospy.Time.now() - dropped_at).to_sec()))
        worst, _ = self.recent_error(4.0)  # the ranges carried it meanwhile
        self.assertLess(worst, 0.3)
        with self.lock:
            type(self).odometry_on = True
        level, message, values = self.wait_for(lambda l, m, v: v.get("motion (last estimate)") == "odometry", 5.0)
        self.assertGreaterEqual(int(values["fallbacks to constant velocity"]), 1)
        self.assertGreaterEqual(int(values["odometry engagements (heading fixed)"]), 2)
        self.wait_for(lambda l, m, v: l == DiagnosticStatus.OK, 5.0)
        rospy.sleep(2.0)
        worst, recent = self.recent_error(1.5)
        self.assertLess(worst, 0.15)
        yaw = 2 * math.atan2(recent[-1].pose.pose.orientation.z, recent[-1].pose.pose.orientation.w)
        d = yaw - truth((recent[-1].header.stamp - self.t0).to_sec())[1]
        self.assertLess(abs(math.atan2(math.sin(d), math.cos(d))), 0.1)


if __name__ == "__main__":
    rospy.init_node("check_odometry_faults")
    rostest.rosrun("uwb_novelty_ekf", "odometry_faults", OdometryFaults)
