#!/usr/bin/env python3
"""rostest: parameters of the ROS layer (see parameters.test)."""
import os
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospkg
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Log

from rostest_support import Recorder, RosoutLog, Site, load_nodelet, wait_for_connection
from uwb_novelty_ekf.msg import NoveltyScores, UwbRanges

NS = "/params"


class Parameters(unittest.TestCase):
    recorder = Recorder()

    @classmethod
    def setUpClass(cls):
        cls.site = Site(rospy.get_param("~config"))
        cls.cfg = cls.site.config
        cls.lock = cls.recorder.lock
        cls.novelty, cls.reports = [], []
        cls.rosout = RosoutLog()
        rospy.Subscriber(NS + "/uwb/novelty", NoveltyScores, lambda m: cls.recorder.store(cls.novelty, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, cls.on_diagnostics)
        cls.pub = rospy.Publisher(NS + "/uwb/ranges", UwbRanges, queue_size=10)

    @classmethod
    def on_diagnostics(cls, msg):
        for s in msg.status:
            if s.name.lstrip("/").startswith("params/") and s.name.endswith(": filter"):
                with cls.lock:
                    cls.reports.append((rospy.get_time(), {kv.key: kv.value for kv in s.values}))

    def publish_for(self, seconds):
        end = rospy.Time.now() + rospy.Duration(seconds)
        while rospy.Time.now() < end:
            self.pub.publish(self.site.ranges((2.0, 1.5), rospy.Time.now()))
            rospy.sleep(0.1)

    def test_diagnostic_period_and_package_url(self):
        wait_for_connection(self, self.pub)
        self.publish_for(4.0)
        with self.lock:
            reports = list(self.reports)
            novelty = list(self.novelty)
        self.assertGreater(len(novelty), 10)
        # The model from package:// is in use: every range has a finite novelty score.
        self.assertTrue(all(np.isfinite(n.scores).all() for n in novelty[-5:]))
        model = os.path.join(rospkg.RosPack().get_path("uwb_novelty_ekf"), "models", "lab_6_anchors.onnx")
        self.assertEqual(reports[-1][1]["model"], model)
        self.assertEqual(reports[-1][1]["model loaded"], "True")
        self.assertEqual(reports[-1][1]["OpenCV threads (process-wide)"], "1")  # ~opencv_threads
        # ~diagnostic_period 0.25 s (the updater's default is 1 s).
        gaps = np.diff([t for t, _ in reports])
        print("diagnostics: %d reports, median period %.3f s" % (len(reports), np.median(gaps)))
        self.assertGreater(len(reports), 8)
        self.assertAlmostEqual(float(np.median(gaps)), 0.25, delta=0.08)

    def test_out_of_range_reconfigure_is_refused_not_clamped(self):
        client = dynamic_reconfigure.client.Client(NS + "/novelty_ekf", timeout=10)
        description = client.get_parameter_descriptions()
        ranges = {d["name"]: (d["min"], d["max"]) for d in description}
        self.assertEqual(ranges["accel_noise_density"], (0.0, 1e6))   # the core's bounds
        self.assertEqual(ranges["variance_min"], (1e-9, 1e6))
        before = client.get_configuration()["accel_noise_density"]
        after = client.update_configuration({"accel_noise_density": 2e6})
        self.assertEqual(after["accel_noise_density"], before, "an out-of-range value was applied or clamped")
        self.rosout.wait_for(self, Log.ERROR, "reconfiguration refused", "accel_noise_density")
        # A request is refused as a whole: nothing of it changes.
        after = client.update_configuration({"gate_threshold": 9.0, "variance_max": -1.0})
        self.assertNotEqual(after["gate_threshold"], 9.0)
        self.assertGreater(after["variance_max"], 0.0)
        # A value inside the bounds applies.
        self.assertEqual(client.update_configuration({"accel_noise_density": 2.0})["accel_noise_density"], 2.0)

    def test_relative_model_path_and_unknown_key_refuse_to_start(self):
        proc = load_nodelet("relative", dict(self.cfg, model="models/lab_6_anchors.onnx"))
        self.assertNotEqual(proc.returncode, 0, proc.stdout + proc.stderr)
        self.rosout.wait_for(self, Log.FATAL, "/relative/novelty_ekf/model", "relative path", "package://")
        model = os.path.join(rospkg.RosPack().get_path("uwb_novelty_ekf"), "models", "lab_6_anchors.onnx")
        proc = load_nodelet("unknown", dict(self.cfg, no_such_key=1.0, model=model))
        self.assertNotEqual(proc.returncode, 0, proc.stdout + proc.stderr)
        self.rosout.wait_for(self, Log.FATAL, "unknown key 'no_such_key'")


if __name__ == "__main__":
    rospy.init_node("check_parameters")
    rostest.rosrun("uwb_novelty_ekf", "parameters", Parameters)
