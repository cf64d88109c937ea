#!/usr/bin/env python3
"""rostest: anchor positions from tf (see anchors_from_tf.test)."""
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
import yaml
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry

from uwb_novelty_ekf.msg import AnchorRange, UwbRanges


class AnchorsFromTf(unittest.TestCase):
    def test_uses_the_tf_positions(self):
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        anchors = {a["id"]: np.array(a["position"], float) for a in cfg["anchors"]}  # the true ones
        broadcaster = tf2_ros.StaticTransformBroadcaster()
        transforms = []
        for a, p in anchors.items():
            t = TransformStamped()
            t.header.stamp = rospy.Time.now()
            t.header.frame_id, t.child_frame_id = "map", a
            t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = p
            t.transform.rotation.w = 1.0
            transforms.append(t)
        broadcaster.sendTransform(transforms)
        odom = []
        rospy.Subscriber("/tfa/uwb/odometry", Odometry, odom.append)
        pub = rospy.Publisher("/tfa/uwb/ranges", UwbRanges, queue_size=10)
        truth = np.array([2.0, 1.5, cfg["tag_height"]])
        deadline = rospy.Time.now() + rospy.Duration(40)
        while len(odom) < 20 and rospy.Time.now() < deadline:
            msg = UwbRanges()
            msg.header.stamp = rospy.Time.now()
            msg.ranges = [AnchorRange(anchor_id=a, range=float(np.linalg.norm(truth - p) + 0.14))
                          for a, p in anchors.items()]
            pub.publish(msg)
            rospy.sleep(0.05)
        self.assertGreaterEqual(len(odom), 20, "the nodelet did not start (tf lookups) or does not publish")
        last = odom[-1].pose.pose.position
        self.assertAlmostEqual(last.x, 2.0, delta=0.1)
        self.assertAlmostEqual(last.y, 1.5, delta=0.1)


if __name__ == "__main__":
    rospy.init_node("check_anchors_from_tf")
    rostest.rosrun("uwb_novelty_ekf", "anchors_from_tf", AnchorsFromTf)
