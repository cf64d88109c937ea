"""The simulated robot's paths (the scenario's `trajectory`): the lab's line, rectangle,
lemniscate and random waypoints, a route on a road network, and the speed profile it
drives them with.

A route (`type: route`, a campus's vehicle): `waypoints` [[x, y], ...], the road network's
junctions and bends in driving order, joined by straight roads whose corners are rounded
to arcs of `corner_radius` m (default 8; smaller where a road is too short for it), as a
vehicle turns at a junction; `closed` (default true) drives it as a loop, else there and
back. The arcs keep the vehicle on the roads (inside each corner by r (1/cos(a/2) - 1)
at most, a the turn): a route drawn along roads stays clear of the buildings beside them,
which `simulate` checks. The speed profile is the other paths': the commanded speed,
max_speed, the lateral acceleration in the arcs, the longitudinal acceleration."""
import math

import numpy as np

def _chaikin(points, closed, iterations=3):
    p = np.asarray(points, float)
    for _ in range(iterations):
        q = p if not closed else np.vstack([p, p[:1]])
        new = []
        for a, b in zip(q[:-1], q[1:]):
            new += [0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b]
        p = np.array(new) if closed else np.vstack([q[:1], new, q[-1:]])
    return p


def _catmull_rom(points, samples_per_segment=40):
    p = np.vstack([points[:1], points, points[-1:]])
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        for t in np.linspace(0, 1, samples_per_segment, endpoint=False):
            out.append(0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2 +
                              (-p0 + 3 * p1 - 3 * p2 + p3) * t ** 3))
    out.append(points[-1])
    return np.array(out)


def _resample(poly, step=0.01):
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, poly = s[keep], poly[keep]
    grid = np.arange(0, s[-1], step)
    return np.column_stack([np.interp(grid, s, poly[:, 0]), np.interp(grid, s, poly[:, 1])])


def _arc(corner, before, after, radius, spacing=0.1):
    """Points of the arc of `radius` rounding the corner `corner` between the straight
    roads from `before` and to `after`, tangent to both (the tangent length clipped to
    half of either road, so that two corners never overlap)."""
    p, u1, u2 = np.asarray(corner, float), np.asarray(corner, float) - before, np.asarray(after, float) - corner
    l1, l2 = np.linalg.norm(u1), np.linalg.norm(u2)
    u1, u2 = u1 / l1, u2 / l2
    turn = math.atan2(u1[0] * u2[1] - u1[1] * u2[0], float(np.dot(u1, u2)))  # signed, + left
    if abs(turn) < 1e-6:
        return [p]
    tangent = min(radius * math.tan(abs(turn) / 2), 0.5 * l1, 0.5 * l2)
    r = tangent / math.tan(abs(turn) / 2)
    start = p - u1 * tangent
    left = np.array([-u1[1], u1[0]]) * math.copysign(1.0, turn)
    centre = start + left * r
    a0 = math.atan2(*(start - centre)[::-1])
    n = max(int(math.ceil(r * abs(turn) / spacing)), 2)
    angles = a0 + np.linspace(0.0, turn, n + 1)
    return list(centre + r * np.column_stack([np.cos(angles), np.sin(angles)]))


def route_path(traj):
    """The route's path (polyline) and whether it is a loop: the waypoints joined by
    straight roads, the corners rounded (_arc). A loop starts halfway along its first road,
    on a straight, the vehicle at rest."""
    w = np.asarray(traj["waypoints"], float)
    radius, closed = float(traj.get("corner_radius", 8.0)), bool(traj.get("closed", True))
    if len(w) < 2:
        raise ValueError("route: give at least two waypoints")
    if not closed:
        points = [w[0]]
        for k in range(1, len(w) - 1):
            points += _arc(w[k], w[k - 1], w[k + 1], radius)
        return np.array(points + [w[-1]]), False
    n = len(w)
    points = [0.5 * (w[0] + w[1])]
    for k in list(range(1, n)) + [0]:
        points += _arc(w[k], w[k - 1], w[(k + 1) % n], radius)
    return np.array(points), True


def base_path(traj, area):
    """One loop of the geometric path (polyline) of a trajectory type."""
    x0, y0, x1, y1 = area
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    kind = traj["type"]
    if kind == "route":
        return route_path(traj)
    if kind == "line":  # along the long axis and back
        return np.array([[x0 + 0.2, cy], [x1 - 0.2, cy], [x0 + 0.2, cy]]), False
    if kind == "rectangle":
        corners = [[x0 + 0.2, y0 + 0.2], [x1 - 0.2, y0 + 0.2], [x1 - 0.2, y1 - 0.2], [x0 + 0.2, y1 - 0.2]]
        return _chaikin(corners, closed=True, iterations=4), True
    if kind == "infinite":  # lemniscate of Gerono across the area
        s = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
        return np.column_stack([cx + (hx - 0.2) * np.sin(s), cy + (hy - 0.2) * np.sin(2 * s)]), True
    if kind == "random":  # random waypoints covering the area, through a smooth spline
        rng = np.random.default_rng(traj.get("waypoint_seed", 0))
        n = int(traj["duration"] * traj.get("speed", 0.7) / 2.0) + 4
        pts = np.column_stack([rng.uniform(x0 + 0.1, x1 - 0.1, n), rng.uniform(y0 + 0.1, y1 - 0.1, n)])
        return np.clip(_catmull_rom(pts), [x0, y0], [x1, y1]), False
    raise ValueError("unknown trajectory type %r" % kind)


def trajectory(traj, area, robot, rate):
    """Samples (t, x, y, yaw, vx, vy) at `rate` Hz for traj['duration'] seconds, along the
    path with the speed limited by the commanded speed, max_speed, lateral acceleration
    in the turns and longitudinal acceleration (the robot starts from rest)."""
    loop, closed = base_path(traj, area)
    duration = float(traj["duration"])
    speed = min(float(traj.get("speed", 0.7)), robot["max_speed"])
    loop_len = np.sum(np.linalg.norm(np.diff(loop, axis=0), axis=1))
    repeats = int(math.ceil(speed * duration * 1.2 / max(loop_len, 1e-6))) + 1
    path = np.vstack([loop] * repeats) if closed else np.vstack([loop if i % 2 == 0 else loop[::-1] for i in range(repeats)])
    path = _resample(path, 0.01)
    d = np.diff(path, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turn = np.abs(np.diff(heading))
    # Curvature over a 0.25 m window: the resampled polyline's vertex-to-vertex turns are noisy.
    curvature = np.convolve(np.concatenate([[0], turn / 0.01, [0]]), np.ones(25) / 25, mode="same")
    # A reversal (the line's ends) is a stop and a turn on the spot.
    v = np.minimum(speed, np.sqrt(robot["max_lateral_accel"] / np.maximum(curvature, 1e-9)))
    v[np.concatenate([[False], turn > 2.5, [False]])] = 0.0
    v[0] = 0.0
    a, ds = robot["max_accel"], 0.01
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * a * ds))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a * ds))
    v = np.maximum(v, 1e-3)  # a stop lasts a moment, not forever
    t_path = np.concatenate([[0], np.cumsum(2 * ds / (v[:-1] + v[1:]))])
    pause = float(traj.get("start_pause", 0.0))  # s standing still at the start (a robot waiting)
    if pause > 0.0:
        t_path = np.concatenate([[0.0], t_path + pause])
        path = np.vstack([path[:1], path])
        heading = np.concatenate([heading[:1], heading])
    t = np.arange(0.0, min(duration, t_path[-1]), 1.0 / rate)
    x, y = np.interp(t, t_path, path[:, 0]), np.interp(t, t_path, path[:, 1])
    yaw = np.interp(t, t_path[:-1], heading)
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    return np.column_stack([t, x, y, yaw, vx, vy])
