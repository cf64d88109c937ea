#!/usr/bin/env python3
"""rostest (model_swap.test): ~reload_model and a reconfigure of `model` while ranges
stream at 100 Hz. Every message sent gets its NoveltyScores (none lost), nothing published
is NaN, each message is scored by exactly one of the two models (checked against
score_ranges, the same C++ runner offline): the old one before the request, the new one
from the first message after the answer; models for other anchors, a corrupt file and a
missing one are refused with the reason and the running model stays."""
import csv
import math
import os
import shutil
import subprocess
import tempfile
import threading
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospy
import rostest
import yaml
from nav_msgs.msg import Odometry
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from rostest_support import Recorder, Site, wait_for_connection
from uwb_novelty_ekf.msg import NoveltyScores, UwbRanges

NS = "/swap/novelty_ekf"
RATE = 100.0  # Hz
MATCH = 1e-5  # m: the reconstruction of one model, as score_ranges gives it (float32 network)


def variant_of(model, folder):
    """The same network with a wider normalisation (other reconstructions of the same ranges)
    and twice the calibrated variance_min."""
    onnx = os.path.join(folder, "variant.onnx")
    shutil.copy(model, onnx)
    sidecar = yaml.safe_load(open(model.replace(".onnx", ".yaml")))
    sidecar["normalization"]["range_min"] = [v - 0.5 for v in sidecar["normalization"]["range_min"]]
    sidecar["normalization"]["range_max"] = [v + 0.5 for v in sidecar["normalization"]["range_max"]]
    sidecar["calibration"]["variance_min"] *= 2.0
    yaml.safe_dump(sidecar, open(os.path.join(folder, "variant.yaml"), "w"))
    return onnx


def corrupt_of(model, folder):
    onnx = os.path.join(folder, "corrupt.onnx")
    with open(onnx, "wb") as f:
        f.write(open(model, "rb").read()[:300])  # a truncated file, its sidecar fine
    shutil.copy(model.replace(".onnx", ".yaml"), os.path.join(folder, "corrupt.yaml"))
    return onnx


def reconstructions(model, ids, rows, folder):
    """score_ranges over `rows` (one range vector per message): the reconstructions."""
    tool = subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", "score_ranges"], text=True).strip()
    src, out = os.path.join(folder, "ranges.csv"), os.path.join(folder, "scores.csv")
    with open(src, "w") as f:
        f.write(",".join(ids) + "\n" + "".join(",".join("%.17g" % r for r in row) + "\n" for row in rows))
    subprocess.check_call([tool, "--model", model, "--input", src, "--output", out])
    with open(out) as f:
        return [[float(row["recon_" + i]) for i in ids] for row in csv.DictReader(f)]


class ModelSwap(unittest.TestCase, Recorder):
    def setUp(self):
        Recorder.__init__(self)
        self.folder = tempfile.mkdtemp()
        self.model = rospy.get_param("~model")
        self.site = Site(rospy.get_param("~config"), self.model)
        self.novelty, self.odom, self.sent, self.a3_marker = [], [], {}, []
        rospy.Subscriber("/swap/uwb/novelty", NoveltyScores, lambda m: self.store(self.novelty, m))
        rospy.Subscriber("/swap/uwb/odometry", Odometry, lambda m: self.store(self.odom, m))
        rospy.Subscriber("/swap/uwb/novelty_markers", MarkerArray, self.on_markers)
        self.pub = rospy.Publisher("/swap/uwb/ranges", UwbRanges, queue_size=1000)
        wait_for_connection(self, self.pub)
        rospy.wait_for_service(NS + "/reload_model", 20.0)
        self.reload = rospy.ServiceProxy(NS + "/reload_model", Trigger)
        self.streaming = True

    def on_markers(self, msg):
        for m in msg.markers:
            if m.ns == "anchors" and m.id == 3 and m.action == m.ADD:
                self.store(self.a3_marker, (rospy.Time.now(), m.pose.position.x))

    def stream(self):
        rng = np.random.default_rng(4)
        rate = rospy.Rate(RATE)
        t = 0.0
        while self.streaming and not rospy.is_shutdown():
            tag = self.site.centre + 1.2 * np.array([math.cos(0.3 * t), math.sin(0.3 * t)])
            msg = self.site.ranges(tag, rospy.Time.now(), rng=rng, noise=0.02)
            with self.lock:
                self.sent[msg.header.stamp] = [r.range for r in msg.ranges]
            self.pub.publish(msg)
            t += 1.0 / RATE
            rate.sleep()

    def swap(self, path):
        rospy.set_param(NS + "/model", path)
        before = rospy.Time.now()
        answer = self.reload()
        return before, rospy.Time.now(), answer

    def test_swap_under_load(self):
        variant = variant_of(self.model, self.folder)
        streamer = threading.Thread(target=self.stream)
        streamer.start()
        rospy.sleep(2.0)
        # A re-surveyed A3 (recalibrate's new position) comes with the swap, from ~anchors.
        anchors = rospy.get_param(NS + "/anchors")
        x3 = anchors[3]["position"][0]
        anchors[3]["position"][0] = x3 + 0.5
        rospy.set_param(NS + "/anchors", anchors)
        asked, answered, ok = self.swap(variant)
        rospy.sleep(1.0)
        other = self.swap(rospy.get_param("~other_anchors_model"))[2]
        corrupt = self.swap(corrupt_of(self.model, self.folder))[2]
        rospy.sleep(1.0)
        client = dynamic_reconfigure.client.Client(NS, timeout=10)
        variant_variance = client.get_configuration(timeout=10)["variance_min"]
        missing = client.update_configuration({"model": "/nonexistent/model.onnx"})
        rospy.sleep(0.5)
        back_asked = rospy.Time.now()
        back = client.update_configuration({"model": self.model})
        back_answered = rospy.Time.now()
        rospy.sleep(1.0)
        self.streaming = False
        streamer.join()
        rospy.sleep(1.0)

        self.assertTrue(ok.success, ok.message)
        self.assertFalse(other.success)
        self.assertIn("anchors", other.message)
        self.assertFalse(corrupt.success)
        self.assertIn("corrupt.onnx", corrupt.message)
        self.assertEqual(missing["model"], variant, "a missing model was taken")
        self.assertEqual(back["model"], self.model)
        # Each model's calibration in force with it (the swap back by reconfigure too).
        original_variance = yaml.safe_load(open(self.model.replace(".onnx", ".yaml")))["calibration"]["variance_min"]
        self.assertAlmostEqual(variant_variance, 2.0 * original_variance, delta=1e-12)
        self.assertAlmostEqual(back["variance_min"], original_variance, delta=1e-12)
        with self.lock:
            sent, novelty, odom = dict(self.sent), list(self.novelty), list(self.odom)
        scored = {n.header.stamp: n for n in novelty}
        self.assertEqual(sorted(scored), sorted(sent), "messages lost (or scored twice)")
        self.assertTrue(all(np.all(np.isfinite(n.reconstructed)) and np.all(np.isfinite(n.variances))
                            for n in novelty))
        self.assertTrue(all(np.all(np.isfinite([o.pose.pose.position.x, o.pose.pose.position.y]))
                            and np.all(np.isfinite(o.pose.covariance)) for o in odom))
        stamps = sorted(sent)
        ids = [a for a, _, _ in self.site.anchors]
        expected = {name: dict(zip(stamps, reconstructions(path, ids, [sent[s] for s in stamps], self.folder)))
                    for name, path in (("old", self.model), ("new", variant))}

        def which(stamp):
            got = scored[stamp].reconstructed
            matches = [name for name, e in expected.items() if np.max(np.abs(np.subtract(got, e[stamp]))) < MATCH]
            self.assertEqual(len(matches), 1, "message at %.3f scored by %s" % (stamp.to_sec(), matches))
            return matches[0]

        phases = [which(s) for s in stamps]
        print("%d messages at %.0f Hz: %d old, %d new; reload answered in %.1f ms" % (
            len(stamps), RATE, phases.count("old"), phases.count("new"), (answered - asked).to_sec() * 1e3))

        # One model per stretch: old, new from the swap, old again after the reconfigure. A
        # message switches when it is processed, which the reorder window delays (20 ms
        # here), so its stamp may be a little before the request.
        switches = [(stamps[i], phases[i]) for i in range(1, len(stamps)) if phases[i] != phases[i - 1]]
        self.assertEqual([p for _, p in switches], ["new", "old"], "the models' stretches")
        in_flight = rospy.Duration(0.2)
        self.assertTrue(asked - in_flight <= switches[0][0] <= answered, "swapped at %.3f, asked %.3f answered %.3f"
                        % (switches[0][0].to_sec(), asked.to_sec(), answered.to_sec()))
        self.assertTrue(back_asked - in_flight <= switches[1][0] <= back_answered)
        self.assertEqual(phases[0], "old")
        self.assertGreater(phases.count("new"), 2.0 * RATE)
        with self.lock:
            marker = list(self.a3_marker)
        self.assertTrue(any(abs(x - x3) < 1e-6 for t, x in marker if t < asked), "A3's marker before the swap")
        self.assertTrue(any(abs(x - x3 - 0.5) < 1e-6 for t, x in marker if answered < t < back_asked),
                        "A3's re-surveyed position not in force after the swap")


if __name__ == "__main__":
    rospy.init_node("check_model_swap")
    rostest.rosrun("uwb_novelty_ekf", "model_swap", ModelSwap)
