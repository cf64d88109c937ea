#!/usr/bin/env python3
"""rostest: the default deployment on a robot with wheel odometry (see robot_chain.test).

The test is the robot: it broadcasts odom -> base_link (its odometry frame rotated and
shifted against the map), base_link -> uwb_tag (the tag 0.3 m ahead of the base) and the
tag's ranges to the lab's anchors while driving a circle. Phase 1 publishes ranges
without odometry; phase 2 adds it."""
import math
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TransformStamped, TwistWithCovarianceStamped
from nav_msgs.msg import Odometry
from tf2_msgs.msg import TFMessage

from rostest_support import Recorder, Site, wait_for_connection
from uwb_novelty_ekf.msg import UwbRanges

ARM = np.array([0.3, 0.0])          # the tag in the base frame
ODOM_YAW = 0.6                      # the odom frame's heading in the map
ODOM_ORIGIN = np.array([1.0, 0.5])  # the odom frame's origin in the map
RADIUS, SPEED = 1.2, 0.4            # the base's circle
NOISE = 0.01                        # m, range noise


def rot(yaw, v):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def quaternion(yaw):
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


class Robot:
    def __init__(self, centre):
        self.centre = centre

    def at(self, t):
        """Base position, velocity and heading in the map at t seconds of driving."""
        w = SPEED / RADIUS
        a = w * t
        base = self.centre + RADIUS * np.array([math.sin(a), -math.cos(a)])
        velocity = SPEED * np.array([math.cos(a), math.sin(a)])
        return base, velocity, a

    def tag(self, t):
        base, _, yaw = self.at(t)
        return base + rot(yaw, ARM)


class RobotChain(unittest.TestCase, Recorder):
    @classmethod
    def setUpClass(cls):
        # The site's antenna delays, as the model was calibrated on: the ranges carry them.
        cls.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        cls.robot = Robot(cls.site.centre)

    def setUp(self):
        Recorder.__init__(self)
        self.odometry, self.velocity, self.tf_pairs, self.filter = [], [], set(), {}
        self.tf_buffer = tf2_ros.Buffer(rospy.Duration(60))
        self.listener = tf2_ros.TransformListener(self.tf_buffer)
        self.broadcaster = tf2_ros.TransformBroadcaster()
        self.static = tf2_ros.StaticTransformBroadcaster()
        self.ranges = rospy.Publisher("/uwb/ranges", UwbRanges, queue_size=100)
        rospy.Subscriber("/uwb/odometry", Odometry, lambda m: self.store(self.odometry, m))
        rospy.Subscriber("/uwb/velocity", TwistWithCovarianceStamped, lambda m: self.store(self.velocity, m))
        rospy.Subscriber("/tf", TFMessage, self.on_tf)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        wait_for_connection(self, self.ranges)
        self.rng = np.random.default_rng(5)

    def on_tf(self, msg):
        caller = msg._connection_header.get("callerid", "?")
        with self.lock:
            for t in msg.transforms:
                self.tf_pairs.add((t.header.frame_id, t.child_frame_id, caller))

    def on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.endswith(": filter"):
                with self.lock:
                    self.filter = {"level": s.level, "message": s.message,
                                   **{kv.key: kv.value for kv in s.values}}

    def publish_ranges(self, t, stamp):
        self.ranges.publish(self.site.ranges(self.robot.tag(t), stamp, "uwb_tag", self.rng, NOISE))

    def publish_odom(self, t, stamp):
        base, _, yaw = self.robot.at(t)
        in_odom = rot(-ODOM_YAW, base - ODOM_ORIGIN)
        m = TransformStamped()
        m.header.stamp = stamp
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.transform.translation.x, m.transform.translation.y = in_odom
        (m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z,
         m.transform.rotation.w) = quaternion(yaw - ODOM_YAW)
        self.broadcaster.sendTransform(m)

    def drive(self, t0, seconds, odometry):
        """Drives from t0 for `seconds`: ranges at 20 Hz, odometry at 50 Hz (if on)."""
        start = rospy.Time.now()
        rate = rospy.Rate(100)
        tick = 0
        while not rospy.is_shutdown():
            now = rospy.Time.now()
            elapsed = (now - start).to_sec()
            if elapsed > seconds:
                break
            t = t0 + elapsed
            if odometry and tick % 2 == 0:
                self.publish_odom(t, now)
            if tick % 5 == 0:
                self.publish_ranges(t, now)
            tick += 1
            rate.sleep()
        return start

    def test_default_deployment_on_a_robot_with_odometry(self):
        arm = TransformStamped()
        arm.header.stamp = rospy.Time.now()
        arm.header.frame_id, arm.child_frame_id = "base_link", "uwb_tag"
        arm.transform.translation.x, arm.transform.translation.y = ARM
        arm.transform.rotation.w = 1.0
        self.static.sendTransform(arm)

        # Phase 1: no odometry yet. The nodelet must not publish a transform that would
        # give base_link a parent, and must say why.
        self.drive(0.0, 4.0, odometry=False)
        with self.lock:
            nodelet_pairs = {(p, c) for p, c, caller in self.tf_pairs if "uwb_tag" not in c}
            status = dict(self.filter)
        self.assertEqual(nodelet_pairs, set(), "tf published without the robot's odometry")
        self.assertEqual(status.get("level"), DiagnosticStatus.WARN, status)
        self.assertIn("no odom -> base_link transform", status.get("message", ""))
        self.assertGreater(int(status["odom transform missing (tf not published)"]), 0)

        # Phase 2: the robot's odometry runs; 30 s of a circle (1.6 turns).
        start = self.drive(4.0, 30.0, odometry=True)
        rospy.sleep(1.0)
        # The last 6 s of driving (afterwards the nodelet publishes predictions of a robot
        # that the test no longer moves).
        window = (start + rospy.Duration(24.0), start + rospy.Duration(30.0))
        with self.lock:
            pairs = set(self.tf_pairs)
            odometry = [o for o in self.odometry if window[0] < o.header.stamp <= window[1]]
            velocity = [v for v in self.velocity if window[0] < v.header.stamp <= window[1]]
            status = dict(self.filter)

        # REP-105: base_link has exactly one parent (odom, from the robot); the nodelet
        # publishes map -> odom and nothing else.
        parents = {p for p, c, _ in pairs if c == "base_link"}
        self.assertEqual(parents, {"odom"}, pairs)
        ours = {(p, c) for p, c, caller in pairs if caller != rospy.get_name()}
        self.assertEqual(ours, {("map", "odom")}, pairs)
        self.assertEqual(status.get("heading known (from odometry)"), "True", status)
        self.assertEqual(status.get("lever arm applied"), "True", status)

        # The base estimate within 5 cm of the base, where ignoring the lever arm would
        # be off by the arm (0.3 m); tf's chain puts the base there too.
        self.assertGreater(len(odometry), 50)
        base_err, tag_err, chain_err, yaw_err = [], [], [], []
        for o in odometry:
            t = 4.0 + (o.header.stamp - start).to_sec()
            base, velocity_true, yaw = self.robot.at(t)
            est = np.array([o.pose.pose.position.x, o.pose.pose.position.y])
            base_err.append(np.linalg.norm(est - base))
            tag_err.append(np.linalg.norm(est - self.robot.tag(t)))
            self.assertEqual(o.child_frame_id, "base_link")
            try:
                tr = self.tf_buffer.lookup_transform("map", "base_link", o.header.stamp, rospy.Duration(0.5))
            except tf2_ros.TransformException:
                continue
            chain = np.array([tr.transform.translation.x, tr.transform.translation.y])
            chain_err.append(np.linalg.norm(chain - base))
            q = tr.transform.rotation
            chain_yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            yaw_err.append(abs(math.remainder(chain_yaw - yaw, 2 * math.pi)))
            # nav_msgs/Odometry: the twist in the base frame (forward speed, no sideways).
            self.assertAlmostEqual(o.twist.twist.linear.x, SPEED, delta=0.1)
            self.assertAlmostEqual(o.twist.twist.linear.y, 0.0, delta=0.1)
        print("base error: median %.3f max %.3f m; the tag is %.3f m away; chain median %.3f m, yaw %.3f rad"
              % (np.median(base_err), np.max(base_err), np.median(tag_err), np.median(chain_err),
                 np.median(yaw_err)))
        worst = np.argsort(base_err)[-3:]
        print("worst: " + ", ".join("%.2f s: %.3f m from the base, %.3f m from the tag" % (
            (odometry[i].header.stamp - start).to_sec(), base_err[i], tag_err[i]) for i in worst))
        self.assertLess(np.max(base_err), 0.05)
        self.assertGreater(np.min(tag_err), 0.2, "the estimate is at the tag: the lever arm was not applied")
        self.assertGreater(len(chain_err), 0.5 * len(odometry))
        self.assertLess(np.max(chain_err), 0.05)
        self.assertLess(np.max(yaw_err), 0.05)
        # The world-frame velocity (uwb/velocity) is the base's.
        self.assertGreater(len(velocity), 50)
        velocity_err = []
        for v in velocity:
            self.assertEqual(v.header.frame_id, "map")
            _, true_v, _ = self.robot.at(4.0 + (v.header.stamp - start).to_sec())
            velocity_err.append(np.linalg.norm(np.array([v.twist.twist.linear.x, v.twist.twist.linear.y]) - true_v))
        print("world velocity error: median %.3f max %.3f m/s" % (np.median(velocity_err), np.max(velocity_err)))
        self.assertLess(np.median(velocity_err), 0.05)
        self.assertLess(np.max(velocity_err), 0.2)


if __name__ == "__main__":
    rospy.init_node("check_robot_chain")
    rostest.rosrun("uwb_novelty_ekf", "robot_chain", RobotChain)
