#!/usr/bin/env python3
"""Writes test/data/scenario_5_4anchors_perturbed.bag: the stream a real robot sends, made
from scenario_5_4anchors_odometry.bag (the perturbed_playback rostest plays it into the
nodelet and compares with replay_bag). Range messages: every 9th recorded 0.13 s late (after
the next one, within the reorder window), every 13th recorded twice, one recorded 0.5 s late
(beyond the window: dropped as stale by both), none for 5 s (a gap), three stamped 0 and three
1000 s ahead of their record time (refused by both). Odometry: its stamp stuck for 1 s.
  /usr/bin/python3 test/make_perturbed_bag.py"""
import copy
import os

import rosbag
import rospy

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "data", "scenario_5_4anchors_odometry.bag")
TARGET = os.path.join(HERE, "data", "scenario_5_4anchors_perturbed.bag")
GAP = (1012.0, 1017.0)         # s of stamps without ranges
STUCK_ODOMETRY = (1020.0, 1021.0)


def perturbed(messages):
    out, k = [], 0
    for topic, msg, t in messages:
        stamp = msg.header.stamp.to_sec() if hasattr(msg, "header") else t.to_sec()
        if topic == "/odom" and STUCK_ODOMETRY[0] <= stamp < STUCK_ODOMETRY[1]:
            msg.header.stamp = rospy.Time(STUCK_ODOMETRY[0])
        if topic != "/uwb/ranges":
            out.append((t, topic, msg))
            continue
        if GAP[0] <= stamp < GAP[1]:
            continue
        k += 1
        late = 0.5 if k == 150 else 0.13 if k % 9 == 0 else 0.0
        out.append((t + rospy.Duration(late), topic, msg))
        if k % 13 == 0:
            out.append((t + rospy.Duration(0.001), topic, copy.deepcopy(msg)))
        if k in (50, 60, 70, 80, 90, 100):
            bad = copy.deepcopy(msg)
            bad.header.stamp = rospy.Time(0) if k <= 70 else msg.header.stamp + rospy.Duration(1000.0)
            out.append((t + rospy.Duration(0.05), topic, bad))
    return sorted(out, key=lambda m: m[0])


def main():
    with rosbag.Bag(SOURCE) as bag:
        messages = list(bag.read_messages())
    with rosbag.Bag(TARGET, "w") as bag:
        for t, topic, msg in perturbed(messages):
            bag.write(topic, msg, t)
    print("wrote " + TARGET)


if __name__ == "__main__":
    main()
