"""2D geometry of the simulated lab: segments, polygons, vertical prisms (obstacles)."""
import numpy as np


def _orient(a, b, c):
    """Twice the signed area of triangle abc (> 0: counter-clockwise)."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def segments_intersect(p1, p2, q1, q2):
    """True when the closed segments p1-p2 and q1-q2 share a point."""
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 != 0 and d2 != 0 and d3 != 0 and d4 != 0:
        return True

    def on_segment(a, b, c):  # c collinear with a-b: is it between them?
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return ((d1 == 0 and on_segment(q1, q2, p1)) or (d2 == 0 and on_segment(q1, q2, p2)) or
            (d3 == 0 and on_segment(p1, p2, q1)) or (d4 == 0 and on_segment(p1, p2, q2)))


def point_in_polygon(p, polygon):
    """Even-odd rule; points on the boundary may go either way."""
    x, y = p
    inside = False
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def segment_polygon_crossing(p1, p2, polygon):
    """Parameters t in [0, 1] along p1->p2 where the segment is inside the polygon, as
    (t_enter, t_exit), or None when the segment misses it. Convex and concave polygons."""
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    d = p2 - p1
    ts = [0.0, 1.0]
    n = len(polygon)
    for i in range(n):
        a, b = np.asarray(polygon[i], float), np.asarray(polygon[(i + 1) % n], float)
        e = b - a
        denom = d[0] * e[1] - d[1] * e[0]
        if abs(denom) < 1e-15:
            continue
        w = a - p1
        t = (w[0] * e[1] - w[1] * e[0]) / denom
        u = (w[0] * d[1] - w[1] * d[0]) / denom
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            ts.append(t)
    ts = sorted(set(ts))
    inside = [(t0, t1) for t0, t1 in zip(ts[:-1], ts[1:]) if point_in_polygon(p1 + d * (t0 + t1) / 2, polygon)]
    if not inside:
        return None
    return inside[0][0], inside[-1][1]


def distance_point_segment(p, a, b):
    p, a, b = (np.asarray(v, float) for v in (p, a, b))
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-18), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def path_through_prism(tag, anchor, polygon, height):
    """Length (m, in 3D) of the straight tag->anchor path inside a vertical prism with
    base `polygon` on the floor and top at `height`; 0 when the path misses it."""
    tag, anchor = np.asarray(tag, float), np.asarray(anchor, float)
    crossing = segment_polygon_crossing(tag[:2], anchor[:2], polygon)
    if crossing is None:
        return 0.0
    t0, t1 = crossing
    z0, z1 = tag[2] + t0 * (anchor[2] - tag[2]), tag[2] + t1 * (anchor[2] - tag[2])
    # Clip the part of [t0, t1] where the path is below the prism's top.
    if z0 > height and z1 > height:
        return 0.0
    if z0 != z1:
        t_top = t0 + (height - z0) / (z1 - z0) * (t1 - t0)
        if z0 > height:
            t0 = t_top
        elif z1 > height:
            t1 = t_top
    return float(max(t1 - t0, 0.0) * np.linalg.norm(anchor - tag))
