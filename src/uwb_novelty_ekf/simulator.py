"""Simulator of the paper's lab and scenarios: robot trajectories, UWB ranges, bags.

Range model (per tag-anchor pair and ranging epoch), each term with its physical reason:

* Line of sight: r = d + b_i + e_mp + n, with d the true 3D distance, b_i a constant
  per-anchor offset and n ~ N(0, los_sigma^2).
  - b_i (~0.1 m): residual of the antenna-delay calibration. Decawave's DW1000 adds the
    antenna delay of both ends to every two-way-ranging time of flight; a few hundred ps
    of calibration error is 5-15 cm (Decawave APS014, "Antenna delay calibration of DW1000
    based products"). The paper's fitted q = 0.115 m is of this size.
  - n, los_sigma = 3.5 cm: DW1000 datasheet ranging precision (+-10 cm, 2-5 cm std in LoS).
* Multipath, e_mp >= 0, smooth in position: a reflection whose excess path length D over
  the direct path is shorter than the pulse width (~1 ns, 0.3 m) overlaps with the direct
  pulse and pulls the detected first path late (Decawave APS006 part 1, "Channel effects
  on communications range and time stamp accuracy"; position-dependent range bias as in
  Ledergerber and D'Andrea, "Ultra-wideband range measurement model with Gaussian
  processes", IEEE CCTA 2017). Each wall and the floor is an image source (image method):
  e_mp = sum_k a_k * D_k * exp(-D_k / pulse_width). The floor term matters for a ground
  robot: its tag is only 0.3 m above the floor.
* NLoS, when the tag-anchor path crosses an obstacle (a vertical prism: 2D polygon and a
  height, static or present only in a time window). The first path is delayed
  (Alavi and Pahlavan, "Modeling of the TOA-based distance measurement error using UWB
  indoor radio measurements", IEEE Comm. Letters 2006: positive NLoS bias, larger spread):
  - dielectric (wood, concrete): the wave crosses the material slower, excess
    (sqrt(eps_r) - 1) * thickness crossed;
  - metal: nothing crosses it; the first path is the shortest detour around its edges or
    over its top (diffraction), excess = detour - d;
  plus a wider Gaussian (material sigma), a heavy positive tail (with probability
  tail_prob an exponential excess of mean tail_mean: the weakened first path is missed
  and a later one detected) and missing ranges (probability `missing`: the receiver
  reports no valid first path; Decawave APS011, "Sources of error in DW1000 based
  two-way ranging schemes").
* Gross outliers (rate outlier_rate): a wrong first-path detection adds U(outlier_range)
  (APS011).

Terms of sites larger than one radio cell (a campus: cfg/scenarios/campus), each absent
from the other sites, whose ranges they leave as they were:
* Hearing radius (an anchor's `radius`, else the site's range_model.hearing_radius, m):
  no range beyond it. The link budget: the first path's power falls with the distance
  (20 log10 d in free space, faster over the ground) and beyond some distance it is
  below the receiver's preamble-detection threshold: a few hundred metres in line of
  sight at the DW1000's lowest data rate, less for a low antenna or a weak transmitter.
* Buildings (the site's `buildings`: obstacles in every scenario, of a material with
  `excess: building`): nothing crosses them (tens of metres of reinforced concrete and
  coated glass). The first path is the one diffracted around a vertical edge or over
  the roof, excess = that detour - d (buildings.py). The bent path's loss grows with
  the detour (knife-edge diffraction, ITU-R P.526: a function of the detour alone), so
  deeper in the shadow no first path is detected: beyond the material's `max_detour`
  (m, the site's: real campuses show NLoS of 1-10 m behind buildings) the range is
  missing; within it the material's sigma, tail and missing apply as for the other
  obstacles. A tag beside a building hears an anchor behind its corner with a few
  metres of NLoS; one behind its middle does not hear it. A route (trajectories.py)
  keeps the vehicle on the roads, which simulate() checks.

* Site changes after the calibration (a scenario's `anchor_changes`: the drift
  monitor's test): from time `at` on, an anchor's antenna sits `move` [dx, dy, dz] m from
  its configured position (re-mounted, knocked) and/or its ranges are `offset` m longer
  (a changed antenna delay: a new cable, a firmware update, temperature). The site's
  configuration keeps the position it was calibrated with.

Nothing here knows about the filter: the error comes from geometry and materials only.
"""
import math
import os

import numpy as np
import yaml

from . import buildings, geometry
from .error_field import RangeErrorField
from .hearing import hearing_radius
from .simulated_odometry import ODOMETRY_SEED_STREAM, simulate_odometry  # noqa: F401 (simulator.simulate_odometry)
from .trajectories import base_path, trajectory  # noqa: F401 (simulator.trajectory)


# --------------------------------------------------------------------------- files

def load_yaml(path):
    with open(path) as f:
        return yaml.safe_load(f)


def load_site(path):
    """A site file. With `base: OTHER.yaml` (a path relative to it) the other site, with
    this file's keys on top: a section (a mapping) is merged key by key, anything else
    replaced, and a key set to null removes the base's (the persistent-errors sites are
    the paper's lab, the 60 m site and the compact array with their error processes)."""
    site = load_yaml(path)
    base = site.pop("base", None)
    if base is None:
        return site
    return _merged(load_site(os.path.join(os.path.dirname(os.path.abspath(path)), base)), site)


def _merged(base, over):
    out = dict(base)
    for key, value in over.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def scale_scenario(scenario, lab, factor):
    """The same scenario in a site `factor` times larger in x and y: walls, area, anchors
    (heights kept), obstacles (footprints, plate distances) and trajectories; the robot
    keeps its speed, so durations and the obstacles' timing scale too. For checking that
    the calibration, not the size of the site, sets the filter's scale."""
    f = float(factor)
    if lab.get("buildings") or scenario["trajectory"]["type"] == "route":
        raise ValueError("scale: a site with buildings or a route on roads is not scaled (its geometry is its own)")
    xy = lambda p: [p[0] * f, p[1] * f] + list(p[2:])
    lab["walls"] = [xy(w) for w in lab["walls"]]
    lab["area"] = [v * f for v in lab["area"]]
    for a in lab["anchors"]:
        a["position"] = xy(a["position"])
    lab["name"] = "%s_x%g" % (lab["name"], f)
    scenario["trajectory"]["duration"] = scenario["trajectory"]["duration"] * f
    for o in scenario.get("obstacles", []):
        for key in ("center", "size"):
            if key in o:
                o[key] = [v * f for v in o[key]]
        for key in ("distance", "width"):
            if key in o:
                o[key] = o[key] * f
        if "polygon" in o:
            o["polygon"] = [xy(p) for p in o["polygon"]]
        if o.get("active"):
            o["active"] = [t * f for t in o["active"]]
    field = lab["range_model"].get("error_field")
    if field:
        field["length_scale"] = field["length_scale"] * f


def load_scenario(path, scale=1.0):
    """A scenario with its lab, obstacles resolved to polygons; `scale` != 1: the same
    scenario in a larger (or smaller) site (scale_scenario)."""
    scenario = load_yaml(path)
    lab_path = os.path.join(os.path.dirname(os.path.abspath(path)), scenario["lab"])
    scenario["lab"] = load_site(lab_path)
    scenario["lab_path"] = lab_path
    if scale != 1.0:
        scale_scenario(scenario, scenario["lab"], scale)
    anchors = {a["id"]: np.array(a["position"], float) for a in scenario["lab"]["anchors"]}
    # The site's buildings stand in every scenario, before the scenario's own obstacles.
    scenario["obstacles"] = [resolve_obstacle(o, anchors, scenario["lab"]["area"])
                             for o in scenario["lab"].get("buildings", []) + scenario.get("obstacles", [])]
    return scenario


def resolve_obstacle(spec, anchors, area):
    """Obstacle spec -> {name, material, polygon, height, active}. Shapes: `polygon`,
    `box` (center, size), `plate` (in front of an anchor, facing the area's centre)."""
    o = dict(spec)
    shape = o.get("shape", "polygon")
    if shape == "box":
        (cx, cy), (sx, sy) = o["center"], o["size"]
        o["polygon"] = [[cx - sx / 2, cy - sy / 2], [cx + sx / 2, cy - sy / 2],
                        [cx + sx / 2, cy + sy / 2], [cx - sx / 2, cy + sy / 2]]
    elif shape == "plate":
        a = anchors[o["in_front_of"]][:2]
        centre = np.array([(area[0] + area[2]) / 2, (area[1] + area[3]) / 2])
        u = (centre - a) / np.linalg.norm(centre - a)  # towards the area
        n = np.array([-u[1], u[0]])                    # along the plate
        c = a + u * o.get("distance", 0.35)
        half_w, half_t = o.get("width", 0.7) / 2, o.get("thickness", 0.03) / 2
        o["polygon"] = [list(c + s * half_w * n + t * half_t * u) for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    elif shape != "polygon":
        raise ValueError("obstacle %r: unknown shape %r" % (o.get("name"), shape))
    o["polygon"] = [[float(x), float(y)] for x, y in o["polygon"]]
    o["active"] = o.get("active")  # [t_start, t_end] in s from the start, or None: always
    return o


def obstacle_active(obstacle, t):
    w = obstacle["active"]
    return w is None or (w[0] <= t < w[1])


def write_site_config(path, lab, anchor_ids, model_file=None,
                      generated_by="scripts/make_default_models from cfg/scenarios/lab.yaml"):
    """The configuration file of a simulated site: frames, tag height, the anchors in
    `anchor_ids` order; with `model_file` also the model and mode (the shipped
    configurations); without, what train_autoencoder --config takes."""
    anchors = {a["id"]: a for a in lab["anchors"]}
    lines = [
        "# Configuration of the simulated lab (%s) with %d anchors." % (lab["name"], len(anchor_ids)),
        "# Generated by %s; see" % generated_by,
        "# doc/configuration.md for every key and its default.",
        "world_frame: %s" % lab.get("world_frame", "map"),
        "base_frame: base_link",
        "tag_height: %.3f" % lab["tag_height"],
        "anchors:                          # order = autoencoder input order",
    ]
    for a in anchor_ids:
        x, y, z = anchors[a]["position"]
        lines.append('  - {id: "%s", position: [%.3f, %.3f, %.3f]}' % (a, x, y, z))
    # What a user of the site sets beyond the defaults (the campus: max_range above its ranges).
    lines += ["%s: %s" % (key, value) for key, value in lab.get("configuration", {}).items()]
    if model_file:
        lines += ["model: %s" % model_file, "mode: novelty_full",
                  "# Site calibration: in the model's sidecar (%s); paper_defaults: true restores the paper's "
                  "constants." % model_file.replace(".onnx", ".yaml")]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


# --------------------------------------------------------------------------- ranges

class RangeModel:
    def __init__(self, lab, obstacles, rng):
        self.lab, self.obstacles, self.rng = lab, obstacles, rng
        self.m = lab["range_model"]
        walls = lab["walls"]
        self.walls = [(np.array(walls[i], float), np.array(walls[(i + 1) % len(walls)], float)) for i in range(len(walls))]
        spec = self.m.get("error_field")
        self.field = RangeErrorField(spec, [a["id"] for a in lab["anchors"]]) \
            if spec and float(spec.get("sigma", 0.0)) > 0.0 else None

    def multipath(self, tag, anchor):
        """Positive, smooth range error from the walls' and the floor's reflections."""
        d = np.linalg.norm(tag - anchor)
        tau = self.m["pulse_width"]
        images = [(self.lab["floor_reflection"], np.array([anchor[0], anchor[1], -anchor[2]]))]
        for a, b in self.walls:
            e = (b - a) / np.linalg.norm(b - a)
            p = anchor[:2] - a
            mirrored = a + 2 * np.dot(p, e) * e - p
            # The specular point must lie on the wall segment.
            seg_t = None
            dd = tag[:2] - mirrored
            denom = dd[0] * e[1] - dd[1] * e[0]
            if abs(denom) > 1e-12:
                w = a - mirrored
                seg_t = (w[0] * dd[1] - w[1] * dd[0]) / denom
            if seg_t is not None and 0.0 <= seg_t <= np.linalg.norm(b - a):
                images.append((self.lab["wall_reflection"], np.array([mirrored[0], mirrored[1], anchor[2]])))
        err = 0.0
        for amplitude, image in images:
            excess = np.linalg.norm(tag - image) - d
            err += amplitude * excess * math.exp(-excess / tau)
        return err

    def metal_detour(self, tag, anchor, obstacle):
        """Shortest path around the obstacle's vertical edges or over its top, minus the
        direct path (the first path of a diffracted wave)."""
        d = np.linalg.norm(tag - anchor)
        best = math.inf
        direction = anchor[:2] - tag[:2]
        length2 = max(np.dot(direction, direction), 1e-12)
        for vx, vy in obstacle["polygon"]:
            s = np.clip(np.dot(np.array([vx, vy]) - tag[:2], direction) / length2, 0, 1)
            corner = np.array([vx, vy, tag[2] + s * (anchor[2] - tag[2])])
            best = min(best, np.linalg.norm(corner - tag) + np.linalg.norm(anchor - corner))
        crossing = geometry.segment_polygon_crossing(tag[:2], anchor[:2], obstacle["polygon"])
        if crossing is not None:
            s = 0.5 * (crossing[0] + crossing[1])
            top = np.array([*(tag[:2] + s * direction), obstacle["height"]])
            best = min(best, np.linalg.norm(top - tag) + np.linalg.norm(anchor - top))
        return max(best - d, 0.0)

    def measure(self, tag, anchor_pos, anchor_bias, t, anchor_scale=0.0, anchor_id=None, radius=math.inf):
        """One range (m), or None for a missing one. `anchor_scale`: the anchor's range
        scale error (range = (1 + scale) x distance + ...): what a wrong speed of light in a
        firmware, a clock that runs fast or a long antenna cable does; 0 in the lab.
        `anchor_id`: whose error field applies (RangeErrorField; none without one).
        `radius`: the anchor's hearing radius (m; none beyond it)."""
        rng, m = self.rng, self.m
        d = float(np.linalg.norm(tag - anchor_pos))
        sigma, excess, p_missing, tail = m["los_sigma"], 0.0, 0.0, None
        heard = d <= radius  # beyond it nothing to compute, but the draws below are made
        for o in self.obstacles if heard else ():
            if not obstacle_active(o, t):
                continue
            inside = geometry.path_through_prism(tag, anchor_pos, o["polygon"], o["height"])
            if inside <= 0.0:
                continue
            mat = self.lab["materials"][o["material"]]
            if mat["excess"] == "building":
                detour = buildings.diffraction_excess(tag, anchor_pos, o)
                heard = heard and detour <= mat["max_detour"]
                excess += detour
            elif mat["excess"] == "metal":
                excess += self.metal_detour(tag, anchor_pos, o)
            else:
                excess += (math.sqrt(mat["eps_r"]) - 1.0) * inside
            sigma = max(sigma, mat["sigma"])
            p_missing = 1 - (1 - p_missing) * (1 - mat["missing"])
            tail = mat if tail is None or mat["tail_mean"] > tail["tail_mean"] else tail
        # Random draws in a fixed order whatever the branch, so that one scenario's noise
        # does not depend on whether another anchor was blocked.
        u_missing, u_tail, tail_draw = rng.random(), rng.random(), rng.exponential(1.0)
        noise, u_outlier, outlier = rng.normal(0.0, 1.0), rng.random(), rng.uniform(*m["outlier_range"])
        if not heard or u_missing < p_missing:
            return None
        r = (1.0 + anchor_scale) * d + anchor_bias + self.multipath(tag, anchor_pos) + excess + sigma * noise
        if self.field is not None and anchor_id is not None:
            r += float(self.field(anchor_id, tag[:2]))
        if tail is not None and u_tail < tail["tail_prob"]:
            r += tail["tail_mean"] * tail_draw
        if u_outlier < m["outlier_rate"]:
            r += outlier
        return max(r, 0.01)


def simulate(scenario, anchor_ids=None, seed=None, progress=False):
    """Runs a scenario. Returns (ground_truth [N x 6: t, x, y, yaw, vx, vy],
    epochs [list of (t, [(anchor_id, range), ...])]) with t from 0."""
    lab = scenario["lab"]
    rng = np.random.default_rng(scenario.get("seed", 0) if seed is None else seed)
    m = lab["range_model"]
    gt = trajectory(scenario["trajectory"], lab["area"], lab["robot"], m["ground_truth_rate"])
    buildings.check_route(gt, scenario["obstacles"], lab.get("materials", {}))
    model = RangeModel(lab, scenario["obstacles"], rng)
    anchors = [a for a in lab["anchors"] if anchor_ids is None or a["id"] in anchor_ids]
    all_anchors = lab["anchors"]
    changes = _anchor_changes(scenario, all_anchors)
    radii = {a["id"]: hearing_radius(lab, a) for a in all_anchors}
    epochs = []
    times = np.arange(0.0, gt[-1, 0], 1.0 / m["rate"])
    iterator = times
    if progress:
        from tqdm import tqdm
        iterator = tqdm(times, desc=scenario["name"], unit="epoch", leave=False)
    for t in iterator:
        x, y = np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])
        tag = np.array([x, y, lab["tag_height"]])
        ranges = []
        # Every anchor is drawn even when left out of this layout, so that the 4-, 5- and
        # 6-anchor bags of a scenario share the same noise on the anchors they share.
        for a in all_anchors:
            move, offset = changes.get(a["id"], (None, None))
            changed = move is not None and t >= move[0]
            position = np.array(a["position"], float) + (move[1] if changed else 0.0)
            bias = a.get("bias", 0.0) + (offset if changed else 0.0)
            r = model.measure(tag, position, bias, t, a.get("scale", 0.0), a["id"], radii[a["id"]])
            if r is not None and a in anchors:
                ranges.append((a["id"], r))
        epochs.append((float(t), ranges))
    return gt, epochs


def _anchor_changes(scenario, anchors):
    """{anchor id: ((at, move [3]), offset)} from the scenario's `anchor_changes`."""
    known = {a["id"] for a in anchors}
    out = {}
    for c in scenario.get("anchor_changes", []):
        if c["anchor"] not in known:
            raise ValueError("anchor_changes: unknown anchor %r (the site has %s)" % (c["anchor"], sorted(known)))
        move = np.array(c.get("move", [0.0, 0.0, 0.0]), float)
        out[c["anchor"]] = ((float(c["at"]), move), float(c.get("offset", 0.0)))
    return out


# --------------------------------------------------------------------------- bags

BAG_START = 1000.0  # s: stamps of simulated bags start here (any positive time works)


def write_bag(path, gt, epochs, world_frame="map", tag_frame="uwb_tag", round_robin=False, rate=10.0,
              odometry=None, odom_frame="odom", base_frame="base_link"):
    """/uwb/ranges (UwbRanges) and /ground_truth/pose (PoseStamped, tag position on the
    ground plane) per doc/interfaces.md. With round_robin, one anchor per message, spread
    evenly over the epoch, like TWR drivers that poll the anchors in turn. With
    `odometry` (simulate_odometry's rows): /odom (nav_msgs/Odometry, odom -> base_link,
    twist in the base frame) and the same pose on /tf, as a robot's driver publishes them."""
    import rosbag
    import rospy
    from geometry_msgs.msg import PoseStamped, TransformStamped
    from nav_msgs.msg import Odometry
    from tf2_msgs.msg import TFMessage
    from uwb_novelty_ekf.msg import AnchorRange, UwbRanges

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with rosbag.Bag(path, "w") as bag:
        out = []
        for t, x, y, yaw, _, _ in gt:
            msg = PoseStamped()
            msg.header.stamp = rospy.Time.from_sec(BAG_START + t)
            msg.header.frame_id = world_frame
            msg.pose.position.x, msg.pose.position.y = float(x), float(y)
            msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            out.append((msg.header.stamp, "/ground_truth/pose", msg))
        for t, ranges in epochs:
            groups = [[r] for r in ranges] if round_robin else [ranges]
            for k, group in enumerate(groups):
                if not group:
                    continue
                msg = UwbRanges()
                msg.header.stamp = rospy.Time.from_sec(BAG_START + t + (k / (len(groups) * rate) if round_robin else 0.0))
                msg.header.frame_id = tag_frame
                msg.ranges = [AnchorRange(anchor_id=a, range=float(r)) for a, r in group]
                out.append((msg.header.stamp, "/uwb/ranges", msg))
        for t, x, y, yaw, v, w in odometry if odometry is not None else []:
            stamp = rospy.Time.from_sec(BAG_START + t)
            qz, qw = math.sin(yaw / 2), math.cos(yaw / 2)
            odom = Odometry()
            odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp, odom_frame, base_frame
            odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
            odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = qz, qw
            # A driver's fixed diagonal (diff_drive_controller style); z, roll, pitch unused.
            odom.pose.covariance = [0.0] * 36
            odom.twist.covariance = [0.0] * 36
            for i, value in enumerate([1e-3, 1e-3, 1e6, 1e6, 1e6, 3e-2]):
                odom.pose.covariance[7 * i] = value
                odom.twist.covariance[7 * i] = value
            odom.twist.twist.linear.x, odom.twist.twist.angular.z = float(v), float(w)
            out.append((stamp, "/odom", odom))
            tf = TransformStamped()
            tf.header.stamp, tf.header.frame_id, tf.child_frame_id = stamp, odom_frame, base_frame
            tf.transform.translation.x, tf.transform.translation.y = float(x), float(y)
            tf.transform.rotation.z, tf.transform.rotation.w = qz, qw
            out.append((stamp, "/tf", TFMessage(transforms=[tf])))
        for stamp, topic, msg in sorted(out, key=lambda e: (e[0], e[1])):
            bag.write(topic, msg, t=stamp)
