"""Reading doc/interfaces.md bags from Python (training and evaluation)."""
import numpy as np


def read_range_messages(bag_path, topic="/uwb/ranges"):
    """[(stamp_s, [(anchor_id, range), ...]), ...] in bag order. rosbag builds the message
    classes from the bag's own definitions, so no generated code is needed."""
    import rosbag

    out = []
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            out.append((msg.header.stamp.to_sec(), [(r.anchor_id, r.range) for r in msg.ranges]))
    return out


def has_topic(bag_path, topic):
    """Whether the bag has messages on `topic`."""
    import rosbag

    with rosbag.Bag(bag_path) as bag:
        return bag.get_message_count(topic_filters=[topic]) > 0


def read_ground_truth(bag_path, topic="/ground_truth/pose"):
    """N x 3 array (stamp_s, x, y), sorted by stamp; empty (0 x 3) without the topic."""
    import rosbag

    rows = []
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            rows.append((msg.header.stamp.to_sec(), msg.pose.position.x, msg.pose.position.y))
    rows = np.array(rows, dtype=float).reshape(-1, 3)
    return rows[np.argsort(rows[:, 0], kind="stable")]


def read_ground_truth_yaw(bag_path, topic="/ground_truth/pose"):
    """N x 2 array (stamp_s, yaw) of the ground truth's orientation, sorted by stamp; empty
    (0 x 2) without the topic."""
    import rosbag

    rows = []
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            q = msg.pose.orientation
            rows.append((msg.header.stamp.to_sec(), 2.0 * np.arctan2(q.z, q.w)))
    rows = np.array(rows, dtype=float).reshape(-1, 2)
    return rows[np.argsort(rows[:, 0], kind="stable")]


def read_odometry(bag_path, topic="/odom"):
    """N x 4 (stamp, x, y, yaw) of the bag's nav_msgs/Odometry, sorted by stamp; empty
    (0 x 4) without the topic."""
    import rosbag

    rows = []
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            yaw = np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
            rows.append((msg.header.stamp.to_sec(), p.x, p.y, yaw))
    rows = np.array(rows, dtype=float).reshape(-1, 4)
    return rows[np.argsort(rows[:, 0], kind="stable")]


def interpolate_ground_truth(gt, stamps):
    """Ground-truth (x, y) at `stamps` (linear); NaN outside the ground truth's span."""
    stamps = np.asarray(stamps, float)
    xy = np.column_stack([np.interp(stamps, gt[:, 0], gt[:, 1]), np.interp(stamps, gt[:, 0], gt[:, 2])])
    outside = (stamps < gt[0, 0]) | (stamps > gt[-1, 0])
    xy[outside] = np.nan
    return xy


def range_vectors(messages, anchor_ids, hold=0.5):
    """Autoencoder samples from range messages: one row (ranges of `anchor_ids`, in that
    order) per message at which every anchor has a valid range no older than `hold`
    seconds. With one message per epoch this is one row per complete epoch; with
    asynchronous drivers (one anchor per message) it samples and holds the latest range
    of each anchor. Returns (stamps [M], ranges [M x N])."""
    index = {a: i for i, a in enumerate(anchor_ids)}
    latest = np.full(len(anchor_ids), np.nan)
    latest_t = np.full(len(anchor_ids), -np.inf)
    stamps, rows = [], []
    for t, ranges in messages:
        for a, r in ranges:
            i = index.get(a)
            if i is not None and np.isfinite(r) and r > 0:
                latest[i], latest_t[i] = r, t
        if np.all(t - latest_t <= hold):
            stamps.append(t)
            rows.append(latest.copy())
    return np.array(stamps), np.array(rows).reshape(-1, len(anchor_ids))


def automatic_hold(messages, anchor_ids, factor=1.5):
    """A sample-and-hold window for range_vectors from the data itself: `factor` times
    the slowest anchor's median interval between ranges (0.15 s for a 10 Hz driver that
    reports every anchor per message; ~0.8 s for four anchors in turn at 7.8 Hz)."""
    last, gaps = {}, {a: [] for a in anchor_ids}
    for t, ranges in messages:
        for a, r in ranges:
            if a in gaps and np.isfinite(r) and r > 0:
                if a in last and t > last[a]:
                    gaps[a].append(t - last[a])
                last[a] = t
    medians = [np.median(g) for g in gaps.values() if g]
    if not medians:
        raise ValueError("no anchor of %s has two ranges in the bags" % list(anchor_ids))
    return float(factor * max(medians))


def slice_bag(source, target, start, end):
    """Writes the messages of `source` recorded at bag times [start, end) (s since its
    first message) to `target`: a time block of a run, e.g. the part after a site change."""
    import rosbag

    with rosbag.Bag(source) as bag, rosbag.Bag(target, "w") as out:
        t0 = bag.get_start_time()
        for topic, msg, t in bag.read_messages():
            if start <= t.to_sec() - t0 < end:
                out.write(topic, msg, t)
    return target
