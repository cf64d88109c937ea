#!/usr/bin/env python3
"""rostest (driver_adapter.test): each fixture driver layout through driver_adapter gives the
estimates of the same epochs fed as UwbRanges directly (to 1e-9), an invalid slot left out;
configurations the driver's type does not fit, or bad values, are refused with the
parameter and field named, and nothing is published."""
import os
import subprocess
import sys
import unittest

import rosbag
import rospy
import rostest
from nav_msgs.msg import Odometry

from rostest_support import Recorder, wait_for_connection, wait_for_outbound_connection
from uwb_novelty_ekf.msg import AnchorRange, UwbRanges

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures"))
import driver_fixtures as fx  # noqa: E402

EPOCH_RATE = 40.0  # epochs per second of wall time (the bag's are 10 Hz: 4x)
TOLERANCE = 1e-9   # m, m^2: the same numbers through the same filter


def run_adapter(namespace, params, **kwargs):
    rospy.set_param("/%s/driver_adapter" % namespace, params)
    # The devel space's wrapper (rosrun would also find scripts/driver_adapter and ask which).
    tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "driver_adapter"],
                                   text=True).strip()
    cmd = [tool, "__name:=driver_adapter", "__ns:=/" + namespace]
    env = dict(os.environ, PATH="/usr/bin:" + os.environ.get("PATH", ""))
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)


class DriverAdapter(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.odom = {}
        self.odom_subscribers = []
        for kind in ("via", "direct"):
            for layout in fx.LAYOUTS:
                ns = "/%s_%s" % (kind, layout)
                self.odom[ns] = []
                self.odom_subscribers.append(
                    rospy.Subscriber(ns + "/uwb/odometry", Odometry, lambda m, w=self.odom[ns]: self.store(w, m)))

    def test_layouts_give_the_estimates_of_direct_input(self):
        classes = {layout: fx.classes(layout) for layout in fx.LAYOUTS}
        drivers = {layout: rospy.Publisher(fx.adapter_params(layout)["driver_topic"],
                                           classes[layout][fx.type_name(layout)], queue_size=1000)
                   for layout in fx.LAYOUTS}
        direct = {layout: rospy.Publisher("/direct_%s/uwb/ranges" % layout, UwbRanges, queue_size=1000)
                  for layout in fx.LAYOUTS}
        for p in list(drivers.values()) + list(direct.values()):
            wait_for_connection(self, p)
        for layout in fx.LAYOUTS:  # the adapters' own output to their filters
            wait_for_outbound_connection(self, "/via_%s/novelty_ekf_driver_adapter" % layout, "/via_%s/uwb/ranges" % layout)
        for s in self.odom_subscribers:
            wait_for_connection(self, s)
        epochs = {layout: 0 for layout in fx.LAYOUTS}
        rate = rospy.Rate(EPOCH_RATE)
        with rosbag.Bag(rospy.get_param("~bag")) as bag:
            for _, msg, _ in bag.read_messages(topics=["/uwb/ranges"]):
                ranges = [(r.anchor_id, r.range) for r in msg.ranges]
                for layout in fx.LAYOUTS:
                    messages, as_ranges = fx.driver_messages(layout, classes[layout], msg.header.stamp,
                                                             "uwb_tag", ranges)
                    for m in messages:
                        drivers[layout].publish(m)
                    for stamp, frame_id, rs in as_ranges:
                        out = UwbRanges()
                        out.header.stamp, out.header.frame_id = stamp, frame_id
                        out.ranges = [AnchorRange(anchor_id=a, range=r) for a, r in rs]
                        direct[layout].publish(out)
                        epochs[layout] += 1
                rate.sleep()
        self.wait_until_settled()
        for layout in fx.LAYOUTS:
            with self.lock:
                via = {o.header.stamp: o for o in self.odom["/via_" + layout]}
                ref = {o.header.stamp: o for o in self.odom["/direct_" + layout]}
            self.assertGreater(len(ref), 0.95 * epochs[layout], layout + ": estimates of the direct input")
            self.assertEqual(sorted(via), sorted(ref), layout + ": the same stamps estimated")
            worst = max(max(abs(via[s].pose.pose.position.x - ref[s].pose.pose.position.x),
                            abs(via[s].pose.pose.position.y - ref[s].pose.pose.position.y),
                            max(abs(a - b) for a, b in zip(via[s].pose.covariance, ref[s].pose.covariance)))
                        for s in ref)
            self.assertLessEqual(worst, TOLERANCE, layout)

    def wait_until_settled(self, seconds=30.0):
        """Until every filter's estimates stopped arriving for a second (the adapters' path
        has one hop more than the direct one, longer on a loaded machine)."""
        deadline = rospy.Time.now() + rospy.Duration(seconds)
        last = None
        while rospy.Time.now() < deadline:
            with self.lock:
                counts = [len(v) for v in self.odom.values()]
            if counts == last:
                return
            last = counts
            rospy.sleep(1.0)

    def refused(self, namespace, params, words, publish=None):
        """Starts an adapter with `params`; it must exit 1 with a FATAL naming `words` and
        publish nothing (on `publish` = (topic, message), the driver's type is sent)."""
        out = []
        rospy.Subscriber("/%s/uwb/ranges" % namespace, UwbRanges, lambda m: self.store(out, m))
        proc = run_adapter(namespace, params)
        if publish:
            pub = rospy.Publisher(publish[0], type(publish[1]), queue_size=10)
            deadline = rospy.Time.now() + rospy.Duration(20.0)
            while proc.poll() is None and rospy.Time.now() < deadline:
                pub.publish(publish[1])
                rospy.sleep(0.1)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            self.fail("%s: the adapter did not exit: %s" % (namespace, proc.stdout.read()))
        output = proc.stdout.read()
        self.assertEqual(proc.returncode, 1, output)
        fatal = [line for line in output.splitlines() if "[FATAL]" in line and "refused" in line]
        self.assertTrue(fatal and all(w in fatal[0] for w in words), "%s: no FATAL naming %s in:\n%s"
                        % (namespace, words, output))
        rospy.sleep(0.5)
        with self.lock:
            self.assertEqual(out, [], namespace + ": published despite the refusal")

    def a_message(self, layout):
        (msg, *_), _ = fx.driver_messages(layout, fx.classes(layout), rospy.Time(1000), "uwb_tag",
                                          [("A0", 3.0), ("A1", 4.0)])
        return msg

    def test_a_missing_field_is_refused_when_the_type_is_known(self):
        params = dict(fx.adapter_params("Ranging"), driver_topic="/driver/bad_ranging", anchor_id_field="anchorid")
        self.refused("missing_field", params, ["anchor_id_field", "no field 'anchorid'", "anchorId"],
                     publish=("/driver/bad_ranging", self.a_message("Ranging")))

    def test_a_field_of_the_wrong_type_is_refused(self):
        params = dict(fx.adapter_params("AnchorDistances"), driver_topic="/driver/bad_anchors", range_field="id")
        self.refused("wrong_type", params, ["range_field", "'id'", "string"],
                     publish=("/driver/bad_anchors", self.a_message("AnchorDistances")))

    def test_bad_values_are_refused_at_start_up(self):
        params = dict(fx.adapter_params("NodeFrame"), range_scale=-0.001)
        self.refused("bad_scale", params, ["range_scale", "> 0"])


if __name__ == "__main__":
    rospy.init_node("check_driver_adapter")
    rostest.rosrun("uwb_novelty_ekf", "driver_adapter", DriverAdapter)
