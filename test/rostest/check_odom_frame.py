#!/usr/bin/env python3
"""rostest: map -> odom -> base_link equals the estimate, heading from odometry."""
import math
import unittest

import rospy
import rostest
import tf2_ros
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry


class OdomFrame(unittest.TestCase):
    def test_map_odom_base_chain(self):
        odom_base = TransformStamped()
        odom_base.header.stamp = rospy.Time.now()
        odom_base.header.frame_id, odom_base.child_frame_id = "odom", "base_link"
        odom_base.transform.translation.x, odom_base.transform.translation.y = 1.0, 0.5
        odom_base.transform.rotation.z, odom_base.transform.rotation.w = math.sin(0.5), math.cos(0.5)
        broadcaster = tf2_ros.StaticTransformBroadcaster()
        broadcaster.sendTransform(odom_base)
        buf = tf2_ros.Buffer()
        tf2_ros.TransformListener(buf)
        odoms = []
        rospy.Subscriber("/uwb/odometry", Odometry, odoms.append)
        deadline = rospy.Time.now() + rospy.Duration(30)
        while len(odoms) < 30 and rospy.Time.now() < deadline:
            rospy.sleep(0.2)
        self.assertGreaterEqual(len(odoms), 30, "no odometry from the nodelet in the existing manager")
        o = odoms[-1]
        t = buf.lookup_transform("map", "base_link", o.header.stamp, rospy.Duration(3.0))
        self.assertAlmostEqual(t.transform.translation.x, o.pose.pose.position.x, delta=1e-6)
        self.assertAlmostEqual(t.transform.translation.y, o.pose.pose.position.y, delta=1e-6)
        q = t.transform.rotation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.assertAlmostEqual(yaw, 1.0, delta=1e-6)
        self.assertTrue(buf.can_transform("map", "odom", rospy.Time(0)))


if __name__ == "__main__":
    rospy.init_node("check_odom_frame")
    rostest.rosrun("uwb_novelty_ekf", "odom_frame", OdomFrame)
