"""Which anchors a simulated tag hears: the hearing radius of each anchor (the link budget)
and, over a run, how many anchors a message holds and each anchor's share of messages
(what `simulate` prints for a site where not every anchor is heard everywhere)."""
import math

import numpy as np


def hearing_radius(lab, anchor):
    """The anchor's hearing radius (m): its own `radius`, else the site's
    range_model.hearing_radius, else none (inf: heard from everywhere, the lab's sites)."""
    return float(anchor.get("radius", lab["range_model"].get("hearing_radius", math.inf)))


def limits_hearing(lab):
    """Whether some anchor may go unheard for more than a moment: a hearing radius or
    buildings on the site."""
    return any(math.isfinite(hearing_radius(lab, a)) for a in lab["anchors"]) or bool(lab.get("buildings"))


def hearing_statistics(epochs, anchor_ids):
    """Of a run's epochs [(t, [(anchor id, range), ...])]: the number of messages (epochs
    with a range), the epochs without any, the median / min / max number of anchors per
    message, how many messages hold k anchors (`histogram`, k -> count) and each anchor's
    share of the messages that hold its range."""
    counts = np.array([len(ranges) for _, ranges in epochs])
    messages = counts[counts > 0]
    heard = {a: 0 for a in anchor_ids}
    for _, ranges in epochs:
        for a, _ in ranges:
            heard[a] = heard.get(a, 0) + 1
    n = max(len(messages), 1)
    return {"epochs": int(len(counts)), "messages": int(len(messages)), "silent_epochs": int(np.sum(counts == 0)),
            "median_anchors": float(np.median(messages)) if len(messages) else 0.0,
            "min_anchors": int(messages.min()) if len(messages) else 0,
            "max_anchors": int(messages.max()) if len(messages) else 0,
            "histogram": {int(k): int(np.sum(messages == k)) for k in np.unique(messages)},
            "share": {a: heard[a] / n for a in heard}}


def median_over_runs(stats):
    """The median number of anchors per message over all messages of several runs'
    hearing_statistics."""
    counts = np.concatenate([np.full(c, k) for s in stats for k, c in s["histogram"].items()] or [np.zeros(0)])
    return float(np.median(counts)) if len(counts) else 0.0


def hearing_line(name, stats):
    """One line of hearing_statistics, as simulate prints it."""
    shares = " ".join("%s %.0f%%" % (a, 100 * s) for a, s in stats["share"].items())
    return ("%s: %d messages (%d epochs without a range), anchors per message median %g (min %d, max %d); "
            "share of the messages per anchor: %s" % (name, stats["messages"], stats["silent_epochs"],
                                                       stats["median_anchors"], stats["min_anchors"],
                                                       stats["max_anchors"], shares))
