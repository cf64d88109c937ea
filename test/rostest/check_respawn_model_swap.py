#!/usr/bin/env python3
"""rostest (respawn_model_swap.test): a model swapped in live is what the next start of
the node runs. The test sets the node's parameters, starts novelty_ekf_node, swaps to a
recalibrated copy of the model (another anchor_bias and variance_min in its sidecar),
kills the node (SIGKILL: a crash) and starts it again without touching the parameter
server, as respawn="true" does: ~model, the calibration in force and the biases applied to
the ranges are the new model's."""
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospy
import rostest
import yaml
from std_srvs.srv import Trigger

from rostest_support import Site, wait_for_connection
from uwb_novelty_ekf.msg import NoveltyScores, UwbRanges

NS = "/respawn/novelty_ekf"
BIAS_CHANGE = 0.07  # m added to every anchor_bias of the recalibrated model


def recalibrated_of(model, folder):
    """The same network, its sidecar's calibration changed as recalibrate changes it."""
    onnx = os.path.join(folder, "recalibrated.onnx")
    shutil.copy(model, onnx)
    sidecar = yaml.safe_load(open(model.replace(".onnx", ".yaml")))
    sidecar["calibration"]["anchor_bias"] = [b + BIAS_CHANGE for b in sidecar["calibration"]["anchor_bias"]]
    sidecar["calibration"]["variance_min"] *= 2.0
    yaml.safe_dump(sidecar, open(os.path.join(folder, "recalibrated.yaml"), "w"))
    return onnx, sidecar["calibration"]


class RespawnModelSwap(unittest.TestCase):
    def setUp(self):
        self.folder = tempfile.mkdtemp()
        self.model = rospy.get_param("~model")
        self.site = Site(rospy.get_param("~config"), self.model)
        self.lock = threading.Lock()
        self.novelty = []
        rospy.Subscriber("/respawn/uwb/novelty", NoveltyScores, self.on_novelty)
        self.pub = rospy.Publisher("/respawn/uwb/ranges", UwbRanges, queue_size=100)
        params = yaml.safe_load(open(rospy.get_param("~config")))
        params.update({"model": self.model, "odom_frame": ""})
        rospy.set_param(NS, params)
        self.node = None

    def tearDown(self):
        if self.node and self.node.poll() is None:
            self.node.kill()
            self.node.wait()

    def on_novelty(self, msg):
        with self.lock:
            self.novelty.append(msg)

    def start_node(self):
        self.node = subprocess.Popen(["rosrun", "uwb_novelty_ekf", "novelty_ekf_node", "__name:=novelty_ekf",
                                      "__ns:=/respawn"], env=dict(os.environ, PATH="/usr/bin:" + os.environ["PATH"]))
        rospy.wait_for_service(NS + "/reload_model", 30.0)
        wait_for_connection(self, self.pub)

    def biases_applied(self):
        """The biases the running filter gives one message of nominal ranges."""
        with self.lock:
            self.novelty = []
        deadline = rospy.Time.now() + rospy.Duration(10.0)
        while rospy.Time.now() < deadline:
            self.pub.publish(self.site.ranges(self.site.centre, rospy.Time.now()))
            rospy.sleep(0.1)
            with self.lock:
                if len(self.novelty) >= 3:
                    return dict(zip(self.novelty[-1].anchor_ids, self.novelty[-1].biases))
        self.fail("no NoveltyScores from the node")

    def test_a_swapped_model_survives_a_respawn(self):
        recalibrated, calibration = recalibrated_of(self.model, self.folder)
        ids = [a for a, _, _ in self.site.anchors]
        self.start_node()
        first = self.biases_applied()
        rospy.set_param(NS + "/model", recalibrated)
        answer = rospy.ServiceProxy(NS + "/reload_model", Trigger)()
        self.assertTrue(answer.success, answer.message)
        swapped = self.biases_applied()
        for i, b in zip(ids, calibration["anchor_bias"]):
            self.assertAlmostEqual(swapped[i], b, delta=1e-6, msg="the swap's anchor_bias of " + i)
            self.assertAlmostEqual(swapped[i] - first[i], BIAS_CHANGE, delta=1e-6)

        self.node.send_signal(signal.SIGKILL)  # a crash; the parameter server keeps what it had
        self.node.wait()
        self.start_node()
        self.assertEqual(rospy.get_param(NS + "/model"), recalibrated, "the restart wrote another model to ~model")
        in_force = dynamic_reconfigure.client.Client(NS, timeout=10).get_configuration(timeout=10)
        self.assertEqual(in_force["model"], recalibrated)
        self.assertAlmostEqual(in_force["variance_min"], calibration["variance_min"], delta=1e-12)
        restarted = self.biases_applied()
        for i, b in zip(ids, calibration["anchor_bias"]):
            self.assertAlmostEqual(restarted[i], b, delta=1e-6, msg="after the respawn, anchor_bias of " + i)

        # A second respawn with the user's own change since: the user's value wins.
        rospy.set_param(NS + "/model", self.model)
        self.node.send_signal(signal.SIGKILL)
        self.node.wait()
        self.start_node()
        self.assertEqual(dynamic_reconfigure.client.Client(NS, timeout=10).get_configuration(timeout=10)["model"],
                         self.model)
        again = self.biases_applied()
        for i in ids:
            self.assertAlmostEqual(again[i], first[i], delta=1e-6)


if __name__ == "__main__":
    rospy.init_node("check_respawn_model_swap")
    rostest.rosrun("uwb_novelty_ekf", "respawn_model_swap", RespawnModelSwap)
