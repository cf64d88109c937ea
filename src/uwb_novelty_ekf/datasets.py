"""Importers of public UWB datasets into doc/interfaces.md bags (and matching configurations).

* LIAS-CUHKSZ planar dynamic dataset (Jiang et al., ICRA 2023; MIT licence): a trolley with
  3 tags, 8 anchors, motion capture. We use tag 0. Its position is the rigid body's
  centroid plus the tag's body-frame offset rotated by the mocap quaternion (qw, qx, qy,
  qz). The quaternions are half-turns about axes in the floor plane: the mocap body frame
  is z-down, while the README's tag offsets read as z-up. Which of the two readings is
  right is decided from the data (the one whose tag track explains the ranges better;
  see lias_tag_track). The UWB and mocap PCs' clocks differ: the offset is estimated from
  the data (see estimate_clock_offset) and applied to the UWB stamps. The README's tag
  offset is not where the tag's antenna ranges from: a fixed offset of a few cm in the
  body frame remains, fitted from the ranges with the mocap's heading (see
  estimate_tag_and_clock_offset, fitted jointly with the clock offset) and added to the
  ground truth.
* TU Chemnitz Labyrinth dataset (libRSF; CC BY-SA 4.0): one anchor per message, 4 anchors
  with 2D positions, differential-drive odometry, 2D ground truth.
"""
import datetime
import os
import sys

import numpy as np

from .range_error_model import robust_sigma

LIAS_ANCHORS = [  # Planar_Dataset/Dynamic README: anchors in the global frame (m)
    (-3.4203, 3.0053, 1.0442), (0.0016, 3.0110, 1.0446), (3.6056, 2.9795, 1.0463), (3.6011, -0.0008, 1.0422),
    (3.5674, -3.0087, 1.0443), (-0.0072, -2.9652, 1.0444), (-3.4673, -2.9587, 1.0445), (-3.4858, -0.0098, 1.0457)]
LIAS_TAG0_OFFSET = np.array([-0.0689, -0.1423, 0.0011])  # tag 0 in the body frame (m)


def _wall_clock(s):
    return datetime.datetime.strptime(s.strip(), "%Y-%m-%d %H:%M:%S.%f").timestamp()


def quaternion_matrix(w, x, y, z):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_lias(folder, run):
    """Returns (uwb_t [N], ranges [N x 8] of tag 0 (NaN missing), mocap_t [M],
    tag0 [M x 3], yaw [M])."""
    uwb_t, ranges = [], []
    with open(os.path.join(folder, "UWB_dynamic_exp_%s.csv" % run)) as f:
        for line in f:
            cells = line.rstrip("\n").split(",")
            if len(cells) < 25:
                cells += [""] * (25 - len(cells))
            uwb_t.append(_wall_clock(cells[0]))
            ranges.append([float(cells[1 + 3 * a]) if cells[1 + 3 * a].strip() else np.nan for a in range(8)])
    mocap_t, centroid, rotations = [], [], []
    with open(os.path.join(folder, "motion_capture_dynamic_exp_%s.csv" % run)) as f:
        next(f)  # header
        for line in f:
            c = line.rstrip("\n").split(",")
            if len(c) < 8 or not c[1].strip():
                continue
            mocap_t.append(_wall_clock(c[0]))
            centroid.append([float(v) for v in c[1:4]])
            rotations.append(quaternion_matrix(*(float(v) for v in c[4:8])))
    return np.array(uwb_t), np.array(ranges), np.array(mocap_t), np.array(centroid), np.array(rotations)


def lias_tag_track(centroid, rotations, z_down):
    """Tag 0 positions and headings. z_down: the README's offset is first turned into the
    z-down body frame (a half-turn about x) before the mocap rotation."""
    offset = LIAS_TAG0_OFFSET * (np.array([1.0, -1.0, -1.0]) if z_down else 1.0)
    tag = centroid + np.einsum("nij,j->ni", rotations, offset)
    flip = np.diag([1.0, -1.0, -1.0]) if z_down else np.eye(3)
    heading = np.einsum("nij,jk->nik", rotations, flip)
    return tag, np.arctan2(heading[:, 1, 0], heading[:, 0, 0])


def range_residual_spread(uwb_t, ranges, mocap_t, tag, offset):
    """Sum over anchors of the median absolute deviation of (range - true distance) when
    the UWB stamps are shifted by `offset` s (each anchor's constant bias removed by its
    median). A wrong offset turns the robot's motion into spread."""
    t = uwb_t + offset
    inside = (t >= mocap_t[0]) & (t <= mocap_t[-1])
    pos = np.column_stack([np.interp(t[inside], mocap_t, tag[:, k]) for k in range(3)])
    total = 0.0
    for a, anchor in enumerate(LIAS_ANCHORS):
        r = ranges[inside, a]
        ok = np.isfinite(r)
        res = r[ok] - np.linalg.norm(pos[ok] - np.array(anchor), axis=1)
        total += np.median(np.abs(res - np.median(res)))
    return total


def estimate_clock_offset(uwb_t, ranges, mocap_t, tag, span=2.0):
    """Offset (s) to add to the UWB stamps: a 10 ms grid over +-span, then a parabola
    through the best point and its neighbours."""
    grid = np.arange(-span, span + 1e-9, 0.01)
    cost = np.array([range_residual_spread(uwb_t, ranges, mocap_t, tag, o) for o in grid])
    k = int(np.argmin(cost))
    if 0 < k < len(grid) - 1:
        c0, c1, c2 = cost[k - 1], cost[k], cost[k + 1]
        denom = c0 - 2 * c1 + c2
        shift = 0.5 * (c0 - c2) / denom if denom > 0 else 0.0
        return float(grid[k] + 0.01 * shift), grid, cost
    return float(grid[k]), grid, cost


def _body_to_world(yaw, offset):
    """A body-frame planar offset [2] turned into the world frame at each heading [N]: [N x 2]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])


def estimate_tag_and_clock_offset(uwb_t, ranges, mocap_t, tag, yaw, clock_offset, max_iterations=30):
    """The planar offset (m, body frame) of the point the ranges measure from relative to
    `tag`, and the clock offset (s, refined from `clock_offset`), fitted together: least
    squares over every range of (range - distance) in the two offsets and one constant bias
    per anchor; ranges more than 5 robust sd from their anchor's median are left out. A
    wrong tag offset is a residual that turns with the robot's heading, the same for every
    anchor seen in the same direction; a clock error one along the motion that grows with
    the speed. Driving forward the two look alike (a body-x offset of v * dt), so they are
    fitted jointly (fitted in turn, the clock takes the offset's along-track part and the
    split depends on the order); only the speed's changes, the turns and the reversing
    tell them apart, so the valley between them is flat (Gauss-Newton iterated until a
    step moves less than 0.1 mm and 0.1 ms). Returns (clock offset, tag offset [2],
    robust sd of the residuals, ranges used, whether it converged within max_iterations)."""
    unwrapped = np.unwrap(yaw)
    def moved(times, offset):  # the point at `offset` in the body frame
        p = np.column_stack([np.interp(times, mocap_t, tag[:, k]) for k in range(3)])
        p[:, :2] += _body_to_world(np.interp(times, mocap_t, unwrapped), offset)
        return p
    offset, clock, converged = np.zeros(2), clock_offset, False
    for _ in range(max_iterations):
        t = uwb_t + clock
        inside = (t >= mocap_t[0] + 0.05) & (t <= mocap_t[-1] - 0.05)
        t = t[inside]
        # The clock's column: the velocity of the moved point, its turn included (a central
        # difference over 0.1 s of the interpolated track: a shorter one stops in the
        # interpolation's ripples along the flat body-x / clock valley).
        pos, velocity = moved(t, offset), (moved(t + 0.05, offset) - moved(t - 0.05, offset))[:, :2] / 0.1
        heading = np.interp(t, mocap_t, unwrapped)
        blocks, rhs, sd = [], [], []
        for a, anchor in enumerate(LIAS_ANCHORS):
            k = np.flatnonzero(np.isfinite(ranges[inside, a]))
            d = pos[k] - np.array(anchor)
            dist = np.linalg.norm(d, axis=1)
            res = ranges[inside, a][k] - dist
            mad = robust_sigma(res)
            keep = np.abs(res - np.median(res)) <= 5 * mad  # (<=: an anchor with a zero spread keeps its ranges)
            u, c, s = d[keep, :2] / dist[keep, None], np.cos(heading[k][keep]), np.sin(heading[k][keep])
            jac = np.zeros((keep.sum(), 3 + len(LIAS_ANCHORS)))
            jac[:, 0] = u[:, 0] * c + u[:, 1] * s  # d distance / d tag offset (body x)
            jac[:, 1] = -u[:, 0] * s + u[:, 1] * c  # (body y)
            jac[:, 2] = np.sum(u * velocity[k][keep], axis=1)  # / d clock offset
            jac[:, 3 + a] = 1.0  # the anchor's bias
            blocks.append(jac)
            rhs.append(res[keep])
            sd.append(mad)
        step = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)[0]
        offset, clock = offset + step[:2], clock + step[2]
        if np.max(np.abs(step[:2])) < 1e-4 and abs(step[2]) < 1e-4:
            converged = True
            break
    return float(clock), offset, float(np.median(sd)), int(sum(len(r) for r in rhs)), converged


LABYRINTH_FULL_FILE = "Data_Indoor_UWB.txt"


def read_labyrinth(folder):
    """Returns (ranges [(t, anchor_id, range, x, y)], odometry [(t, v_right, v_left,
    wheelbase)], ground truth [N x 3: t, x, y]). Reads the 30 s excerpt (Indoor_UWB_Input.txt
    + Indoor_UWB_GT.txt, `point2` lines) or the full 933 s recording (one file,
    Data_Indoor_UWB.txt, `gt2` lines); range and odometry lines have the same columns."""
    ranges, odom, gt = [], [], []
    full = os.path.exists(os.path.join(folder, LABYRINTH_FULL_FILE))
    files = [LABYRINTH_FULL_FILE] if full else ["Indoor_UWB_Input.txt", "Indoor_UWB_GT.txt"]
    for name in files:
        with open(os.path.join(folder, name)) as f:
            for line in f:
                c = line.split()
                if not c:
                    continue
                if c[0] == "range2":
                    ranges.append((float(c[1]), c[6], float(c[2]), float(c[4]), float(c[5])))
                elif c[0] == "odom2diff":
                    odom.append((float(c[1]), float(c[2]), float(c[3]), float(c[5])))
                elif c[0] in ("point2", "gt2"):
                    gt.append((float(c[1]), float(c[2]), float(c[3])))
    return ranges, odom, np.array(gt).reshape(-1, 3)


def write_config(path, anchors, tag_height, model=None, comment=""):
    lines = ["# %s" % l for l in comment.strip().splitlines()] + [
        "world_frame: map", "base_frame: base_link", "tag_height: %.4f" % tag_height, "anchors:"]
    for a, (x, y, z) in anchors:
        lines.append('  - {id: "%s", position: [%.4f, %.4f, %.4f]}' % (a, x, y, z))
    if model:
        lines.append("model: %s" % model)
    lines.append("mode: %s" % ("novelty_full" if model else "static"))
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _pose_msg(t, x, y, yaw, frame="map"):
    import rospy
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.stamp = rospy.Time.from_sec(t)
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y = float(x), float(y)
    m.pose.orientation.z, m.pose.orientation.w = float(np.sin(yaw / 2)), float(np.cos(yaw / 2))
    return m


def _ranges_msg(t, pairs):
    import rospy
    from uwb_novelty_ekf.msg import AnchorRange, UwbRanges

    m = UwbRanges()
    m.header.stamp = rospy.Time.from_sec(t)
    m.header.frame_id = "uwb_tag"
    m.ranges = [AnchorRange(anchor_id=a, range=float(r)) for a, r in pairs]
    return m


def write_lias_bag(folder, run, bag_path, config_path=None, model=None):
    """Imports one LIAS run. Returns a summary dict (offset found, counts)."""
    import rosbag

    uwb_t, ranges, mocap_t, centroid, rotations = read_lias(folder, run)
    spreads = {}
    for z_down in (False, True):
        track = lias_tag_track(centroid, rotations, z_down)[0]
        spreads[z_down] = range_residual_spread(uwb_t, ranges, mocap_t, track, 0.0)
    z_down = spreads[True] < spreads[False]
    tag, yaw = lias_tag_track(centroid, rotations, z_down)
    coarse_offset, _, _ = estimate_clock_offset(uwb_t, ranges, mocap_t, tag)
    spread_before = range_residual_spread(uwb_t, ranges, mocap_t, tag, coarse_offset)
    offset, tag_offset, _, _, converged = estimate_tag_and_clock_offset(uwb_t, ranges, mocap_t, tag, yaw, coarse_offset)
    if not converged:
        print("import_dataset: WARNING: LIAS run %s: the tag and clock offsets' fit did not converge (last values "
              "used: (%+.1f, %+.1f) cm, %+.3f s)" % (run, 100 * tag_offset[0], 100 * tag_offset[1], offset),
              file=sys.stderr)
    tag = tag.copy()
    tag[:, :2] += _body_to_world(yaw, tag_offset)
    spread = range_residual_spread(uwb_t, ranges, mocap_t, tag, offset)
    ids = ["A%d" % i for i in range(8)]
    t0 = mocap_t[0]
    out = []
    for t, row in zip(uwb_t + offset, ranges):
        pairs = [(a, r) for a, r in zip(ids, row) if np.isfinite(r)]
        if pairs and mocap_t[0] <= t <= mocap_t[-1]:
            out.append((t, "/uwb/ranges", _ranges_msg(t - t0 + 1.0, pairs)))
    for t, p, h in zip(mocap_t, tag, yaw):
        out.append((t, "/ground_truth/pose", _pose_msg(t - t0 + 1.0, p[0], p[1], h)))
    os.makedirs(os.path.dirname(os.path.abspath(bag_path)), exist_ok=True)
    with rosbag.Bag(bag_path, "w") as bag:
        for _, topic, msg in sorted(out, key=lambda e: e[0]):
            bag.write(topic, msg, t=msg.header.stamp)
    tag_height = float(np.mean(tag[:, 2]))
    if config_path:
        write_config(config_path, list(zip(ids, LIAS_ANCHORS)), tag_height, model,
                     "LIAS-CUHKSZ planar dynamic dataset (MIT licence), tag 0; written by import_dataset.")
    return {"run": run, "clock_offset_s": offset, "clock_offset_before_tag_offset_s": coarse_offset,
            "uwb_rows": int(len(uwb_t)), "mocap_rows": int(len(mocap_t)),
            "body_frame_z_down": bool(z_down),
            "tag_offset_body_m": [float(v) for v in tag_offset], "tag_offset_converged": bool(converged),
            "mean_range_mad_m": {"z_up": spreads[False] / 8, "z_down": spreads[True] / 8,
                                 "after_clock_offset": spread_before / 8, "after_tag_offset": spread / 8},
            "tag_height": tag_height,
            "range_messages": sum(1 for e in out if e[1] == "/uwb/ranges")}


def write_labyrinth_bag(folder, bag_path, config_path=None, model=None, start=None, end=None):
    """Imports the Labyrinth run: one anchor per message, /odom from the wheel speeds
    (dead reckoning), /ground_truth/pose. start/end (s from the recording's start): only
    that part, e.g. a training part and a test part of the full recording."""
    import rosbag
    import rospy
    from nav_msgs.msg import Odometry

    ranges, odom, gt = read_labyrinth(folder)
    anchors = {}
    for _, a, _, x, y in ranges:
        anchors.setdefault(a, (x, y))
    t_first = min(r[0] for r in ranges)
    lo = -np.inf if start is None else t_first + start
    hi = np.inf if end is None else t_first + end
    ranges = [r for r in ranges if lo <= r[0] < hi]
    if len(gt):
        gt_all = gt
        gt = gt[(gt[:, 0] >= lo) & (gt[:, 0] < hi)]
        # Dead reckoning starts from the ground truth at the part's start.
        gt_start = gt[0] if len(gt) else gt_all[0]
    out = [(t, "/uwb/ranges", _ranges_msg(t + 1.0, [(a, r)])) for t, a, r, _, _ in ranges]
    x = y = th = 0.0
    if len(gt):
        x, y = gt_start[1], gt_start[2]
    prev = None
    for t, v_first, v_second, wheelbase in [o for o in odom if lo <= o[0] < hi]:
        # The dataset authors' own model (libRSF's Odom2Diff factor): the two wheel speeds
        # are v - b w and v + b w with b the file's "distance between wheels" (a half
        # track), so w = (second - first) / (2 b). Reading the columns as ROS's
        # (v_right - v_left) / track turned the robot the wrong way, 2x too fast.
        v, w = 0.5 * (v_first + v_second), (v_second - v_first) / (2.0 * wheelbase)
        if prev is not None:
            dt = t - prev
            x += v * np.cos(th) * dt
            y += v * np.sin(th) * dt
            th += w * dt
        prev = t
        m = Odometry()
        m.header.stamp = rospy.Time.from_sec(t + 1.0)
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.position.x, m.pose.pose.position.y = x, y
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = np.sin(th / 2), np.cos(th / 2)
        m.twist.twist.linear.x = v
        m.twist.twist.angular.z = w
        out.append((t, "/odom", m))
    for t, gx, gy in gt:
        out.append((t, "/ground_truth/pose", _pose_msg(t + 1.0, gx, gy, 0.0)))
    os.makedirs(os.path.dirname(os.path.abspath(bag_path)), exist_ok=True)
    with rosbag.Bag(bag_path, "w") as bag:
        for _, topic, msg in sorted(out, key=lambda e: (e[0], e[1])):
            bag.write(topic, msg, t=msg.header.stamp)
    if config_path:
        # Only 2D anchor positions are given: anchors and tag in one plane (z = 0).
        write_config(config_path, [(a, (ax, ay, 0.0)) for a, (ax, ay) in sorted(anchors.items())], 0.0, model,
                     "TU Chemnitz Labyrinth dataset (libRSF, CC BY-SA 4.0); written by import_dataset.\n"
                     "2D anchor positions only: anchors and tag in one plane.")
    return {"range_messages": len(ranges), "odometry": sum(1 for e in out if e[1] == "/odom"),
            "ground_truth": int(len(gt)), "anchors": sorted(anchors),
            "span_s": [float(ranges[0][0] - t_first), float(ranges[-1][0] - t_first)] if ranges else []}
