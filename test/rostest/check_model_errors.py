#!/usr/bin/env python3
"""rostest: start-up errors (see model_errors.test)."""
import os
import subprocess
import threading
import time
import unittest

import numpy as np
import rosgraph
import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from rosgraph_msgs.msg import Log
from rostest_support import RosoutLog, load_nodelet, wait_for_outbound_connection, wait_until
from uwb_novelty_ekf.msg import AnchorRange, NoveltyScores, UwbRanges


class ModelErrors(unittest.TestCase):
    def setUp(self):
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        self.anchors = {a["id"]: np.array(a["position"], float) for a in cfg["anchors"]}
        self.lock = threading.Lock()
        self.status, self.novelty = {}, {}
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics)
        for ns in ("missing", "mismatch"):
            rospy.Subscriber("/%s/uwb/novelty" % ns, NoveltyScores, self.on_novelty, ns)
        self.pub = rospy.Publisher("/uwb/ranges", UwbRanges, queue_size=10)

    def on_diagnostics(self, msg):
        with self.lock:
            for s in msg.status:
                self.status[s.name] = s

    def on_novelty(self, msg, ns):
        with self.lock:
            self.novelty[ns] = msg

    def test_start_up_errors(self):
        deadline = rospy.Time.now() + rospy.Duration(30)
        while rospy.Time.now() < deadline:
            msg = UwbRanges()
            msg.header.stamp = rospy.Time.now()
            for a, p in self.anchors.items():
                msg.ranges.append(AnchorRange(anchor_id=a, range=float(np.linalg.norm(np.array([2, 1, 0.3]) - p))))
            self.pub.publish(msg)
            rospy.sleep(0.1)
            with self.lock:
                done = set(self.novelty) == {"missing", "mismatch"} and \
                    sum(1 for n in self.status if n.endswith(": filter")) >= 2
            if done:
                break
        with self.lock:
            status = dict(self.status)
            novelty = dict(self.novelty)
        filters = {n.split(":")[0].strip("/").split("/")[0]: s for n, s in status.items() if n.endswith(": filter")}
        # Missing model: ERROR naming the file, running static.
        self.assertIn("missing", filters)
        self.assertEqual(filters["missing"].level, DiagnosticStatus.ERROR)
        self.assertIn("/nonexistent/site.onnx", filters["missing"].message)
        self.assertEqual({kv.key: kv.value for kv in filters["missing"].values}["mode"], "static")
        self.assertTrue(all(v == 0.01 for v in novelty["missing"].variances))
        # A model for other anchors: ERROR naming both anchor lists, running static.
        self.assertEqual(filters["mismatch"].level, DiagnosticStatus.ERROR)
        self.assertIn("[A0, A2, A3, A5]", filters["mismatch"].message)
        self.assertTrue(all(v == 0.01 for v in novelty["mismatch"].variances))
        # require_model and an invalid parameter: the nodelets refused to start.
        master = rosgraph.Master("/check_model_errors")
        published = {t for t, _ in master.getPublishedTopics("/")}
        self.assertIn("/missing/uwb/odometry", published)

    def test_refusals_log_a_fatal_naming_the_reason(self):
        rosout = RosoutLog()
        # Connected to the manager's /rosout (the nodelets log there) before they start.
        wait_for_outbound_connection(self, "/manager", "/rosout", to=rospy.get_name())
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        models, data = rospy.get_param("~models"), rospy.get_param("~test_data")
        cases = {
            "required": (dict(cfg, model="/nonexistent/site.onnx", require_model=True),
                         ["/nonexistent/site.onnx", "require_model is true, not starting"]),
            "invalid": (dict(cfg, model=models + "/lab_6_anchors.onnx", static_variance=-1.0),
                        ["invalid configuration, not starting", "static_variance: must be in"]),
            "size": (dict(cfg, model=data + "/size_mismatch.onnx", require_model=True),
                     ["size_mismatch", "require_model is true, not starting"]),
        }
        for ns, (params, words) in cases.items():
            proc = load_nodelet(ns, params)
            self.assertNotEqual(proc.returncode, 0, "%s loaded: %s" % (ns, proc.stdout + proc.stderr))
            rosout.wait_for(self, Log.FATAL, *words)
        rospy.sleep(1.0)
        published = {t for t, _ in rosgraph.Master("/check_model_errors").getPublishedTopics("/")}
        for ns in cases:
            self.assertNotIn("/%s/uwb/odometry" % ns, published)


    def test_what_the_node_wrote_is_not_the_users_setting_after_a_respawn(self):
        """A model error runs static and the reconfigure server writes every key into the
        private namespace; once the model is fixed, a respawn (unload, load with the same
        parameter server) runs the user's mode with the model's site calibration."""
        cfg = yaml.safe_load(open(rospy.get_param("~config")))
        models = rospy.get_param("~models")
        ns, name = "respawn", "/respawn/novelty_ekf"
        rospy.set_param(name, dict(cfg, model="/nonexistent/site.onnx"))
        env = dict(os.environ, PATH="/usr/bin:" + os.environ.get("PATH", ""))
        load = ["rosrun", "nodelet", "nodelet", "load", "uwb_novelty_ekf/NoveltyEkfNodelet", "/manager",
                "__name:=novelty_ekf", "__ns:=/" + ns]
        loader = subprocess.Popen(load, env=env)
        self.wait_for_mode(ns, "static")
        self.assertEqual(rospy.get_param(name + "/mode"), "static")  # written back by the reconfigure server
        subprocess.run(["rosrun", "nodelet", "nodelet", "unload", name, "/manager"], env=env, timeout=30, check=True)
        loader.wait(timeout=30)
        with self.lock:
            for key in (name + ": filter", name.lstrip("/") + ": filter"):
                self.status.pop(key, None)
        rospy.set_param(name + "/model", models + "/lab_6_anchors.onnx")  # the user fixes the model
        loader = subprocess.Popen(load, env=env)
        try:
            self.wait_for_mode(ns, "novelty_full")
            sidecar = yaml.safe_load(open(models + "/lab_6_anchors.yaml"))["calibration"]
            # The reconfigure server writes the keys back after the start.
            wait_until(lambda: abs(rospy.get_param(name + "/variance_min", float("nan")) - sidecar["variance_min"])
                       <= 1e-12, 10.0)
            self.assertAlmostEqual(rospy.get_param(name + "/variance_min"), sidecar["variance_min"], delta=1e-12)
        finally:
            subprocess.run(["rosrun", "nodelet", "nodelet", "unload", name, "/manager"], env=env, timeout=30)
            loader.wait(timeout=30)

    def wait_for_mode(self, ns, mode):
        deadline = time.time() + 30.0
        while time.time() < deadline:
            with self.lock:
                s = self.status.get("/%s/novelty_ekf: filter" % ns) or self.status.get("%s/novelty_ekf: filter" % ns)
            values = {kv.key: kv.value for kv in s.values} if s else {}
            if values.get("mode") == mode:
                return
            rospy.sleep(0.2)
        self.fail("/%s never reported mode %s; last %s" % (ns, mode, values))


if __name__ == "__main__":
    rospy.init_node("check_model_errors")
    rostest.rosrun("uwb_novelty_ekf", "model_errors", ModelErrors)
