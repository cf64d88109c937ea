"""Shared by the rostest checkers (imported from their own folder): the simulated site,
range messages, and waiting for the nodelet."""
import os
import subprocess
import threading
import xmlrpc.client

import rosgraph

import numpy as np
import rospy
import yaml
from rosgraph_msgs.msg import Log

from uwb_novelty_ekf.msg import AnchorRange, UwbRanges


class Site:
    """The anchors of a configuration file, with the antenna delays (anchor_bias) of the
    model's calibration when `model` is given: ranges that carry them are nominal."""

    def __init__(self, config_path, model_path=None):
        cfg = yaml.safe_load(open(config_path))
        self.config = cfg
        self.tag_height = cfg.get("tag_height", 0.0)
        bias = [0.0] * len(cfg["anchors"])
        if model_path:
            sidecar = yaml.safe_load(open(model_path.replace(".onnx", ".yaml")))
            bias = sidecar.get("calibration", {}).get("anchor_bias", bias)
        self.anchors = [(a["id"], np.array(a["position"], float), b) for a, b in zip(cfg["anchors"], bias)]
        self.centre = np.mean([p[:2] for _, p, _ in self.anchors], axis=0)

    def range(self, anchor, tag_xy, rng=None, noise=0.0):
        anchor_id, p, bias = anchor
        r = np.linalg.norm(np.array([tag_xy[0], tag_xy[1], self.tag_height]) - p) + bias
        return float(r + (rng.normal(0.0, noise) if rng is not None and noise > 0 else 0.0))

    def ranges(self, tag_xy, stamp, frame_id="uwb_tag", rng=None, noise=0.0):
        msg = UwbRanges()
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
        msg.ranges = [AnchorRange(anchor_id=a[0], range=self.range(a, tag_xy, rng, noise)) for a in self.anchors]
        return msg


class Recorder:
    """Messages of several topics, appended under one lock."""

    def __init__(self):
        self.lock = threading.Lock()

    def store(self, where, msg):
        with self.lock:
            where.append(msg)


def wait_for_connection(test, endpoint, seconds=20.0):
    """Waits until the test's publisher or subscriber `endpoint` is connected to the other
    side (a nodelet subscribed to it, or it to a nodelet's topic: messages sent before are
    lost); fails the test otherwise."""
    deadline = rospy.Time.now() + rospy.Duration(seconds)
    while endpoint.get_num_connections() == 0 and rospy.Time.now() < deadline:
        rospy.sleep(0.1)
    test.assertGreater(endpoint.get_num_connections(), 0, "nothing connected to " + endpoint.name)


def wait_for_outbound_connection(test, node, topic, seconds=20.0, to=None):
    """Waits until `node` (another process) sends `topic` over an established connection,
    as its XML-RPC getBusInfo reports: a chain publisher -> node -> subscriber is only
    complete once the second hop is connected, which the test cannot see from its own
    publishers and which takes longer the more loaded the machine. With `to` (a node name,
    e.g. rospy.get_name()), a connection to that subscriber."""
    master = rosgraph.Master(rospy.get_name())
    deadline = rospy.Time.now() + rospy.Duration(seconds)
    while rospy.Time.now() < deadline:
        try:
            connections = xmlrpc.client.ServerProxy(master.lookupNode(node)).getBusInfo(rospy.get_name())[2]
        except (rosgraph.MasterError, OSError):
            connections = []
        # [id, destination, direction, transport, topic, connected, ...]
        if any(c[2] == "o" and c[4] == topic and c[5] and (to is None or c[1] == to) for c in connections):
            return
        rospy.sleep(0.1)
    test.fail("%s has no connection sending %s%s" % (node, topic, "" if to is None else " to " + to))


def wait_until(condition, seconds):
    """Waits (ROS time) until `condition()` is true, at most `seconds`; returns it. Instead
    of a fixed sleep before assertions: they decide, as they did after the sleep."""
    deadline = rospy.Time.now() + rospy.Duration(seconds)
    while not condition() and rospy.Time.now() < deadline and not rospy.is_shutdown():
        rospy.sleep(0.05)
    return condition()


class RosoutLog:
    """/rosout as it arrives, to assert what a node logged (a FATAL at start-up, ...)."""

    def __init__(self):
        self.recorder = Recorder()
        self.messages = []
        rospy.Subscriber("/rosout", Log, lambda m: self.recorder.store(self.messages, m))

    def find(self, level, *words):
        with self.recorder.lock:
            return [m.msg for m in self.messages if m.level == level and all(w in m.msg for w in words)]

    def wait_for(self, test, level, *words, seconds=10.0):
        deadline = rospy.Time.now() + rospy.Duration(seconds)
        while rospy.Time.now() < deadline:
            found = self.find(level, *words)
            if found:
                return found
            rospy.sleep(0.2)
        with self.recorder.lock:
            last = [m.msg for m in self.messages[-5:]]
        test.fail("no log at level %d with %s; last: %s" % (level, words, last))


def load_nodelet(namespace, params, manager="/manager"):
    """Sets `params` in /NAMESPACE/novelty_ekf and loads the nodelet there into `manager`,
    from the test (so that its start-up logs come after the test subscribed to /rosout).
    Returns the finished `nodelet load` process (a refused nodelet exits non-zero)."""
    rospy.set_param("/%s/novelty_ekf" % namespace, params)
    return subprocess.run(["rosrun", "nodelet", "nodelet", "load", "uwb_novelty_ekf/NoveltyEkfNodelet", manager,
                           "__name:=novelty_ekf", "__ns:=/" + namespace], capture_output=True, text=True, timeout=30,
                          env=dict(os.environ, PATH="/usr/bin:" + os.environ.get("PATH", "")))
