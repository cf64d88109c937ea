#!/usr/bin/env python3
"""rostest: sensor_msgs/Range input, one range per message (see range_input.test)."""
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Range

from rostest_support import Recorder, Site, wait_for_connection, wait_until
from uwb_novelty_ekf.msg import NoveltyScores

NS = "/single"
TAG = np.array([2.5, 1.2])


class RangeInput(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.site = Site(rospy.get_param("~config"), rospy.get_param("~model"))
        self.odom, self.novelty, self.filter = [], [], {}
        rospy.Subscriber(NS + "/uwb/odometry", Odometry, lambda m: self.store(self.odom, m))
        rospy.Subscriber(NS + "/uwb/novelty", NoveltyScores, lambda m: self.store(self.novelty, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        self.pub = rospy.Publisher(NS + "/uwb/range", Range, queue_size=100)
        wait_for_connection(self, self.pub)

    def on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.lstrip("/").startswith("single/") and s.name.endswith(": filter"):
                with self.lock:
                    self.filter = {kv.key: kv.value for kv in s.values}

    def message(self, anchor_id, r):
        m = Range()
        m.header.stamp = rospy.Time.now()
        m.header.frame_id = anchor_id
        m.radiation_type = Range.INFRARED  # sensor_msgs/Range has no UWB type; drivers pick one
        m.field_of_view = 6.28
        m.min_range, m.max_range = 0.1, 30.0
        m.range = r
        return m

    def test_one_range_per_message(self):
        rng = np.random.default_rng(2)
        rate = rospy.Rate(60)  # 10 Hz per anchor
        anchors = self.site.anchors
        for i in range(300):
            anchor = anchors[i % len(anchors)]
            self.pub.publish(self.message(anchor[0], self.site.range(anchor, TAG, rng, 0.02)))
            rate.sleep()
        last_good = rospy.Time.now()
        # Outside [min_range, max_range]: not a measurement.
        beyond = self.message(anchors[0][0], 45.0)
        self.pub.publish(beyond)
        # Until its NoveltyScores and a status counting it are in.
        def counted():
            with self.lock:
                return any(n.header.stamp == beyond.header.stamp for n in self.novelty[-5:]) and \
                    int(self.filter.get("ranges outside [min_range, max_range]", 0)) >= 1
        wait_until(counted, 10.0)
        with self.lock:
            odom, novelty, status = list(self.odom), list(self.novelty), dict(self.filter)
        self.assertGreater(len(novelty), 250)
        self.assertTrue(all(len(n.anchor_ids) == 1 for n in novelty))
        self.assertEqual({n.anchor_ids[0] for n in novelty}, {a for a, _, _ in anchors})
        self.assertFalse(novelty[-1].used[0], "a range beyond max_range was used")
        self.assertGreater(len(odom), 200)
        # The estimates of the last second of ranges (later ones are predictions).
        last = [o for o in odom if last_good - rospy.Duration(1.0) <= o.header.stamp <= last_good]
        errors = [np.linalg.norm(np.array([o.pose.pose.position.x, o.pose.pose.position.y]) - TAG) for o in last]
        print("%d estimates in the last second: error median %.3f max %.3f m" % (len(last), np.median(errors),
                                                                                 np.max(errors)))
        self.assertGreater(len(last), 40)
        self.assertLess(np.max(errors), 0.05)
        self.assertEqual(int(status["ranges outside [min_range, max_range]"]), 1)


if __name__ == "__main__":
    rospy.init_node("check_range_input")
    rostest.rosrun("uwb_novelty_ekf", "range_input", RangeInput)
