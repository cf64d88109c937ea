"""Buildings of a campus-sized site (simulator obstacles of a material with `excess:
building`): no path through them; the first path that remains is diffracted around a
vertical edge or over the roof, and its excess over the straight path is computed here.

A building is tens of metres of walls, floors and furniture with reinforced concrete and
metal-coated glass in them: what crosses it is attenuated far below a UWB receiver's
first-path threshold, so the straight path counts for nothing (unlike the dielectric
obstacles, which it crosses slowed down). What arrives first is the wave diffracted at
the building's edges. Its loss grows with the detour D, the bent path's excess over the
straight one: by the knife-edge model (ITU-R P.526) the loss is a function of the
Fresnel-Kirchhoff parameter v = sqrt(4 D / lambda) alone, about 13 + 10 log10(4 D /
lambda) dB for D >> lambda (32 dB for 1 m at 6.5 GHz, lambda 4.6 cm; 42 dB for 10 m). So
the deeper the tag is in the building's shadow the weaker its first path, and beyond
some detour none is detected: the material's `max_detour` (m). The limit is the site's,
not derived from a link budget: real campuses show NLoS of 1-10 m behind buildings for
seconds (issue 33's recording), more than the knife-edge loss alone would leave
detectable (the neighbouring walls' scattering fills the shadow, which is not traced).
The detour is computed around the footprint's convex hull and over a flat roof, per
building: a path bent round one building and blocked by another adds both excesses.
"""
import math

import numpy as np

from . import geometry


def convex_hull(points):
    """Counter-clockwise convex hull of 2D points (Andrew's monotone chain); collinear
    points dropped."""
    pts = sorted(set((float(x), float(y)) for x, y in points))
    if len(pts) <= 2:
        return pts

    def chain(sequence):
        out = []
        for p in sequence:
            while len(out) >= 2 and geometry._orient(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(pts), chain(reversed(pts))
    return lower[:-1] + upper[:-1]


def _chain_length(points):
    return float(sum(math.dist(a, b) for a, b in zip(points[:-1], points[1:])))


def around_walls(tag, anchor, polygon):
    """Length (m) of the shortest path from tag to anchor around the building's vertical
    edges: in plan the shorter way round the convex hull of its footprint, in 3D with the
    height change spread along it (the walls unfold into a plane). inf when tag or
    anchor is inside the footprint's hull (a notch of a concave building: no bent path
    is modelled there)."""
    tag, anchor = np.asarray(tag, float), np.asarray(anchor, float)
    t2, a2 = (float(tag[0]), float(tag[1])), (float(anchor[0]), float(anchor[1]))
    hull = convex_hull(list(polygon) + [t2, a2])
    if t2 not in hull or a2 not in hull:
        return math.inf
    i, j = hull.index(t2), hull.index(a2)
    n = len(hull)
    forward = [hull[(i + k) % n] for k in range((j - i) % n + 1)]
    backward = [hull[(i - k) % n] for k in range((i - j) % n + 1)]
    planar = min(_chain_length(forward), _chain_length(backward))
    return math.hypot(planar, float(anchor[2] - tag[2]))


def over_roof(tag, anchor, polygon, height):
    """Length (m) of the shortest path from tag to anchor over the building's flat roof,
    in the vertical plane through both: the taut string over the footprint's span at the
    roof's height. inf when the straight path misses the footprint."""
    tag, anchor = np.asarray(tag, float), np.asarray(anchor, float)
    crossing = geometry.segment_polygon_crossing(tag[:2], anchor[:2], polygon)
    if crossing is None:
        return math.inf
    span = float(np.linalg.norm(anchor[:2] - tag[:2]))
    profile = [(0.0, float(tag[2])), (crossing[0] * span, float(height)), (crossing[1] * span, float(height)),
               (span, float(anchor[2]))]
    # Upper hull of the profile: the string passes over the roof's edges where they are
    # above the straight path and ignores them where they are below it.
    out = []
    for p in profile:
        while len(out) >= 2 and geometry._orient(out[-2], out[-1], p) >= 0:
            out.pop()
        out.append(p)
    return _chain_length(out)


def diffraction_excess(tag, anchor, building):
    """Excess (m) of the first path over the straight one when the straight path is
    blocked by `building` (an obstacle: polygon, height): the shorter of the detours
    around its vertical edges and over its roof."""
    d = float(np.linalg.norm(np.asarray(anchor, float) - np.asarray(tag, float)))
    bent = min(around_walls(tag, anchor, building["polygon"]),
               over_roof(tag, anchor, building["polygon"], building["height"]))
    return max(bent - d, 0.0)


def clearance(points, buildings):
    """Per 2D point of `points` [N x 2], its distance (m) to the nearest building's
    footprint: negative inside one (a route must keep it positive: on the roads)."""
    p = np.asarray(points, float).reshape(-1, 2)
    out = np.full(len(p), np.inf)
    for b in buildings:
        polygon = np.asarray(b["polygon"], float)
        a, c = polygon, np.roll(polygon, -1, axis=0)
        inside = np.zeros(len(p), bool)
        nearest = np.full(len(p), np.inf)
        for (x1, y1), (x2, y2) in zip(a, c):
            # even-odd rule, as geometry.point_in_polygon, for all points at once
            crosses = ((y1 > p[:, 1]) != (y2 > p[:, 1])) & \
                (p[:, 0] < x1 + (p[:, 1] - y1) * (x2 - x1) / ((y2 - y1) if y2 != y1 else 1e-300))
            inside ^= crosses
            edge = np.array([x2 - x1, y2 - y1])
            t = np.clip(((p - [x1, y1]) @ edge) / max(edge @ edge, 1e-18), 0.0, 1.0)
            nearest = np.minimum(nearest, np.hypot(*(p - [x1, y1] - t[:, None] * edge).T))
        out = np.minimum(out, np.where(inside, -nearest, nearest))
    return out


def check_route(gt, obstacles, materials):
    """Raises ValueError when the ground truth's path (rows t, x, y, ...) enters a
    building (an obstacle whose material has `excess: building`): a route must keep to
    the roads."""
    inside = [o for o in obstacles if materials[o["material"]]["excess"] == "building"]
    if not inside:
        return
    gap = clearance(np.asarray(gt)[:, 1:3], inside)
    if np.min(gap) <= 0.0:
        k = int(np.argmin(gap))
        raise ValueError("the trajectory enters a building at t = %.1f s, (%.1f, %.1f): route it along the roads"
                         % (gt[k][0], gt[k][1], gt[k][2]))
