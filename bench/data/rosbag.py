"""ROS bags as datasets, and datasets as ROS 2 bags, through the ``rosbags`` package (pure Python,
no ROS install): ROS 1 ``.bag`` files and ROS 2 bags (sqlite3 ``.db3`` or MCAP; the bag folder or
its storage file).

Reading (one streamed pass over the topics used, in time order):

- topics by message type: the one ``sensor_msgs/LaserScan`` topic and the one ``nav_msgs/Odometry``
  topic, or the ones named; with no odometry topic, odometry is the ``/tf`` chain from the odometry
  frame to the base frame;
- one frame per scan, at the scan's header stamp. Odometry is taken at that stamp, interpolated
  linearly (heading on the shorter arc) between the two odometry messages around it; before the
  first or after the last message it is the nearest one. (A CARMEN logger instead writes the last
  odometry message received before the scan, ``odom_at="latest"``: on ACES the two differ by up to
  0.37 m, where the robot moves between an odometry message and the scan);
- the laser's mounting comes from ``/tf_static`` (base frame -> the scan's frame). Its rotation
  turns the beam angles into the base frame. A mounting with a translation makes the poses those of
  the laser: odometry, relations and ground truth are then expressed in the laser frame (recorded in
  the dataset's meta as ``pose_frame``);
- ranges follow REP 117: ``+inf`` or above ``range_max`` is no return, ``-inf`` or below
  ``range_min`` is too close, NaN is an invalid reading. None rejects the bag: each is counted
  (``info`` reports them) and stored so that the estimators skip it (no return at the maximum
  range; too close and invalid as 0, below the minimum range);
- ground truth: a Kuemmerle relations file (``<bag stem>.relations`` beside the bag by default, as
  for CARMEN logs) or a TUM trajectory associated to the scans by timestamp as evo does (nearest
  pose within ``max_diff`` seconds).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from algorithms.types import LidarSpec, MapSpec, se2_between, se2_compose, wrap_angle

from bench.data.dataset import Dataset, pad_geometries, scan_geometries
from bench.data.safe_io import MAX_COORD_M, MAX_TIME_S, check_values, map_spec_around, read_errors
from bench.errors import DatasetError, located
from bench.data.formats import nearest_stamps, yaw_of_quaternion

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
GT_TOPIC = "/ground_truth"  # ground truth poses (nav_msgs/Odometry), as write_rosbag2 writes them


def is_bag(path) -> bool:
    """A ROS 1 bag, a ROS 2 storage file, or a ROS 2 bag folder (with ``metadata.yaml``)."""
    p = Path(path)
    return p.suffix in BAG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").exists())


def _bag_root(p: Path) -> Path:
    if p.suffix in (".db3", ".mcap"):
        return p.parent  # a ROS 2 storage file: the bag is its folder
    return p


def _yaw(q) -> float:
    return float(yaw_of_quaternion(q.x, q.y, q.z, q.w))


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _transforms(msg):
    """(stamp, parent, child, x, y, yaw) of each transform of a tf2_msgs/TFMessage."""
    for tr in msg.transforms:
        v = tr.transform
        yield (_stamp(tr), tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"), v.translation.x, v.translation.y,
               _yaw(v.rotation))


def _pick(path, conns, msgtype, name, what, option):
    if name is not None:
        hit = [c for c in conns if c.topic == name]
        if not hit:
            have = sorted({c.topic for c in conns})
            raise DatasetError(located(path, option, f"no topic {name!r} in the bag (topics: {', '.join(have)})"))
        if hit[0].msgtype != msgtype:
            raise DatasetError(located(path, option, f"topic {name!r} is {hit[0].msgtype}, expected {msgtype}"))
        return hit
    hit = [c for c in conns if c.msgtype == msgtype]
    topics = sorted({c.topic for c in hit})
    if len(topics) > 1:
        raise DatasetError(located(path, option, f"{len(topics)} {what} topics ({', '.join(topics)}): choose one with {option}"))
    return hit


def _arrival_key(conn, i):
    """Where the i-th message of ``conn`` (in the reader's time order) lies in a ROS 1 bag's file:
    (chunk, offset), the order it was written in; None where the reader does not say (ROS 2)."""
    idx = getattr(getattr(conn, "owner", None), "indexes", None)
    try:
        e = idx[conn.id][i]
        return (int(e.chunk_pos), int(e.offset))
    except (TypeError, KeyError, IndexError, AttributeError):
        return None


def _interp_pose(ts, poses, t):
    """Poses (N, 3) at stamps ``ts`` interpolated at times ``t`` (heading unwrapped first)."""
    order = np.argsort(ts, kind="stable")
    ts, poses = ts[order], poses[order]
    th = np.unwrap(poses[:, 2])
    x = np.interp(t, ts, poses[:, 0])
    y = np.interp(t, ts, poses[:, 1])
    a = np.interp(t, ts, th)
    return np.column_stack([x, y, wrap_angle(a)])


def read_rosbag(path, scan_topic: str | None = None, odom_topic: str | None = None, relations="auto", gt=None,
                resolution: float = 0.05, map_margin: float = 20.0, max_diff: float = 0.01, name: str | None = None,
                odom_at: str = "interpolate") -> Dataset:
    """Read a ROS 1 or ROS 2 bag into a Dataset (see the module doc). ``odom_at``: ``"interpolate"``
    (the odometry at each scan's stamp) or ``"latest"`` (the last odometry message received before
    the scan, what a CARMEN logger writes into its laser lines)."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:  # pragma: no cover - rosbags is a dependency
        raise DatasetError(located(path, None, "reading ROS bags needs the 'rosbags' package (pip install rosbags)")) from None

    path = Path(path)
    if not path.exists():
        raise DatasetError(located(path, None, "bag not found"))
    root = _bag_root(path)
    with read_errors(path, "bag", parser_errors=True):  # the rest of the read is wrapped by bench.data.readers.read
        reader = AnyReader([root])
        reader.open()
    try:
        conns = list(reader.connections)
        scan_c = _pick(path, conns, SCAN_TYPE, scan_topic, "laser scan", "--scan-topic")
        if not scan_c:
            raise DatasetError(located(path, None, f"no {SCAN_TYPE} topic in the bag"))
        gt_c = [c for c in conns if c.topic == GT_TOPIC and c.msgtype == ODOM_TYPE] if gt is None else []
        odom_c = _pick(path, [c for c in conns if c.topic != GT_TOPIC], ODOM_TYPE, odom_topic, "odometry", "--odom-topic")
        tf_c = [c for c in conns if c.msgtype == TF_TYPE]
        use = scan_c + odom_c + tf_c + gt_c
        stamps, scans, odo_t, odo_p, gt_t, gt_p = [], [], [], [], [], []
        held = []  # the last odometry message received before each scan (the CARMEN logger's rule)
        tf_dyn: list[tuple] = []  # (stamp, parent, child, x, y, yaw)
        tf_static: dict = {}
        geom = None
        geoms = []
        frame = None
        counts = {"no_return": 0, "too_close": 0, "invalid": 0}
        seen: dict = {}
        scan_keys, odo_keys = [], []  # where each message lies in the bag's file: the order it was recorded in
        for pos, (conn, _t, raw) in enumerate(reader.messages(connections=use)):
            msg = reader.deserialize(raw, conn.msgtype)
            i = seen[id(conn)] = seen.get(id(conn), -1) + 1
            key = _arrival_key(conn, i) or (-1, pos)  # a ROS 2 bag: the reader's (timestamp) order
            if conn.msgtype == SCAN_TYPE:
                scan_keys.append(key)
                g = (len(msg.ranges), round(float(msg.angle_min), 9), round(float(msg.angle_increment), 12),
                     float(msg.range_min), float(msg.range_max))
                if geom is None:
                    geom, frame = g, msg.header.frame_id
                if not g[0]:
                    raise DatasetError(located(path, conn.topic, f"scan {len(scans)} is empty (0 ranges)"))
                geoms.append(g[:3])  # each scan keeps its own beam count, first angle and increment
                with np.errstate(invalid="ignore"):  # a signalling NaN (a damaged float32) is still NaN: counted below
                    r = np.asarray(msg.ranges, dtype=float)
                rmin, rmax = geom[3], geom[4]
                nan = np.isnan(r)
                far = ~nan & (r >= rmax)  # REP 117: at or above range_max (+inf included) is no return
                near = ~nan & (r < rmin)  # -inf included
                counts["no_return"] += int(far.sum())
                counts["too_close"] += int(near.sum())
                counts["invalid"] += int(nan.sum())
                r = np.where(far, rmax, r)
                r = np.where(near | nan, 0.0, r)
                scans.append(r)
                stamps.append(_stamp(msg))
                held.append(odo_p[-1] if odo_p else None)
            elif conn.topic == GT_TOPIC and gt_c:
                q = msg.pose.pose.orientation
                gt_t.append(_stamp(msg))
                gt_p.append((msg.pose.pose.position.x, msg.pose.pose.position.y, _yaw(q)))
            elif conn.msgtype == ODOM_TYPE:
                q = msg.pose.pose.orientation
                odo_keys.append(key)
                odo_t.append(_stamp(msg))
                odo_p.append((msg.pose.pose.position.x, msg.pose.pose.position.y, _yaw(q)))
            else:
                static = conn.topic.endswith("tf_static")
                for item in _transforms(msg):
                    if static:
                        tf_static[(item[1], item[2])] = item[3:]
                    else:
                        tf_dyn.append(item)
    finally:
        reader.close()
    if not scans:
        raise DatasetError(located(path, None, "the bag holds no laser scans"))
    # the messages in the order they were written (received; a ROS 2 bag: its reader's order), not by stamp
    so = sorted(range(len(scans)), key=scan_keys.__getitem__)
    scans, stamps, geoms = [scans[k] for k in so], [stamps[k] for k in so], [geoms[k] for k in so]
    scan_keys = [scan_keys[k] for k in so]
    oo = sorted(range(len(odo_t)), key=odo_keys.__getitem__)
    odo_t, odo_p, odo_keys = [odo_t[k] for k in oo], [odo_p[k] for k in oo], [odo_keys[k] for k in oo]
    import bisect

    before = np.array([bisect.bisect_left(odo_keys, key) - 1 for key in scan_keys], np.int64)
    held = [odo_p[b] if b >= 0 else None for b in before]
    t = np.array(stamps, float)
    check_values(path, "scan stamps", t, MAX_TIME_S, "s")
    n, amin, ainc, rmin, rmax = geom
    index, distinct = scan_geometries(geoms)
    angle_list = [a0 + np.arange(k) * inc for k, a0, inc in distinct]
    B = max(len(a) for a in angle_list)
    ranges = np.full((len(scans), B), float(rmax))  # padding after a narrower scan's last beam: never read
    for k, r in enumerate(scans):
        ranges[k, :len(r)] = r
    frame = (frame or "").lstrip("/")
    # odometry: the odometry topic, or the /tf chain odom -> base
    if odo_t:
        base = None
        ot, op = np.array(odo_t, float), np.array(odo_p, float)
        odom_source = odom_c[0].topic
    else:
        chain = [x for x in tf_dyn if x[1] in ("odom", "odom_combined")]
        if not chain:
            raise DatasetError(located(path, None, "no odometry: no nav_msgs/Odometry topic and no odom -> base transform on /tf"))
        base = chain[0][2]
        chain = [x for x in chain if x[2] == base]
        ot = np.array([x[0] for x in chain], float)
        op = np.array([x[3:6] for x in chain], float)
        odom_source = f"/tf ({chain[0][1]} -> {base})"
    check_values(path, f"odometry ({odom_source}) t", ot, MAX_TIME_S, "s")  # bounded before interpolating
    check_values(path, f"odometry ({odom_source}) x y", op[:, :2], MAX_COORD_M)
    if odom_at == "latest" and odo_t:
        first = next((h for h in held if h is not None), op[0])
        odom = np.array([h if h is not None else first for h in held], float)
    elif odom_at in ("interpolate", "latest"):
        odom = _interp_pose(ot, op, t)
        if odo_t and len(odo_t) > 1:
            # between the two odometry messages received around the scan whose stamps bracket it, as
            # the CARMEN reader takes a laser line's: a stamp that jumps back (a clock set back on
            # the logging host) does not mix odometry from before and after the jump
            from bench.data.carmen import _odometry_at

            # ... and where no such pair brackets it, the odometry last received before it (what a
            # CARMEN logger writes into the laser line), not an interpolation across the jump
            odo = np.column_stack([np.array(odo_t, float), np.array(odo_p, float)])
            first = next((h for h in held if h is not None), odo_p[0])
            latest = np.array([h if h is not None else first for h in held], float)
            odom = _odometry_at(latest, t, odo, before)
            odom[:, 2] = wrap_angle(odom[:, 2])
    else:
        raise DatasetError(f"odom_at {odom_at!r}: choose interpolate or latest")
    # the laser's mounting on the base (tf_static base -> laser frame)
    mount = next((v for (par, child), v in tf_static.items() if child == frame), None)
    pose_frame = "base"
    if mount is not None:
        mx, my, myaw = mount
        if abs(mx) > 1e-6 or abs(my) > 1e-6:
            pose_frame = "laser"
            odom = se2_compose(odom, np.array([mx, my, myaw]))
        else:
            angle_list = [a + myaw for a in angle_list]
    angles = angle_list[int(np.argmax([len(a) for a in angle_list]))]
    lidar = LidarSpec(angles=angles, max_range=float(rmax), min_range=float(rmin), range_sigma=0.01)
    spec = map_spec_around(path, odom[:, :2], map_margin, resolution)
    from bench.data.carmen import read_relations, relations_to_frames

    rel, rel_path = None, None
    if relations == "auto":
        cand = root.parent / (root.name.split(".")[0] + ".relations")
        rel_path = cand if cand.exists() else None
    elif relations is not None:
        rel_path = Path(relations)
    if rel_path is not None:
        rel = relations_to_frames(read_relations(rel_path), t, rel_path)
        if pose_frame == "laser":  # relative poses of the laser: T^-1 * rel * T
            rel = _relations_in(rel, np.array(mount))
    gt_arr = np.full_like(odom, np.nan)
    if gt is not None:
        gt_arr = _gt_from_tum(Path(gt), t, max_diff)
    elif gt_t:
        gt_arr = _nearest_poses(np.array(gt_t), np.array(gt_p), t, max_diff, f"{path}: {GT_TOPIC}")
    if np.isfinite(gt_arr).all():
        if pose_frame == "laser":
            gt_arr = se2_compose(gt_arr, np.array(mount))
    meta = {"source": "rosbag", "bag": str(path), "scan_topic": scan_c[0].topic, "odometry": odom_source,
            "laser_frame": frame, "pose_frame": pose_frame, "relations_file": str(rel_path) if rel_path else None,
            "ground_truth_file": str(gt) if gt is not None else None, "range_counts": counts}
    varying = len(distinct) > 1
    return Dataset(name=name or root.name.split(".")[0], t=t, odom=odom, gt=gt_arr, map_spec=spec, ranges=ranges,
                   lidar=lidar, relations=rel, meta=meta, source=str(path), scan_geometry=index if varying else None,
                   angle_sets=pad_geometries(angle_list) if varying else None)


def _relations_in(rel, m):
    """Relations (i, j, dx, dy, dyaw) between base poses, as relations between laser poses T^-1 * r * T."""
    out = rel.copy()
    out[:, 2:5] = se2_between(m, se2_compose(rel[:, 2:5], m))  # T^-1 * (r * T)
    return out


def _gt_from_tum(path: Path, t: np.ndarray, max_diff: float) -> np.ndarray:
    from bench.data.formats import read_tum

    tg, pg = read_tum(path)
    return _nearest_poses(tg, pg, t, max_diff, path)


def _nearest_poses(tg, pg, t, max_diff, where) -> np.ndarray:
    """The pose nearest in time to each scan stamp (evo's association), within ``max_diff`` seconds."""
    idx, off = nearest_stamps(tg, t)
    bad = off > max_diff
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise DatasetError(located(where, None, f"{int(bad.sum())} of {len(t)} scans have no pose within {max_diff:g} s "
                                               f"(the first at t = {t[k]:.6f}, nearest pose {off[k]:.3g} s away)"))
    return np.asarray(pg, float)[idx]


# ----------------------------------------------------------------------------- writing
def write_rosbag2(ds: Dataset, out, storage: str = "sqlite3") -> Path:
    """Write a dataset as a ROS 2 bag folder: ``/scan``, ``/odom`` and ``/tf`` (odom -> base_link)
    per frame, ``/tf_static`` (base_link -> laser, identity), the ground truth as
    ``/ground_truth`` (``nav_msgs/Odometry``, map -> base_link) where there is one, and ``/clock``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    if not ds.has_scans:
        raise DatasetError(f"{ds.name}: a ROS bag needs laser scans; this dataset has none")
    out = Path(out)
    if out.exists():
        raise DatasetError(located(out, None, "exists already: a bag is written into a new folder"))
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}.get(storage)
    if plugin is None:
        raise DatasetError(f"storage {storage!r}: choose sqlite3 or mcap")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Point, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"]
    PoseCov, Twist, TwistCov = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistWithCovariance"]
    Transform, TStamped = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"]
    Odometry, LaserScan, TFMessage, Clock = T[ODOM_TYPE], T[SCAN_TYPE], T[TF_TYPE], T["rosgraph_msgs/msg/Clock"]
    lid = ds.lidar
    zero6 = np.zeros(36)

    def stamp(t):
        ns = int(round(t * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), ns

    def quat(yaw):
        return Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def odom_msg(st, frame, child, p):
        pose = PoseCov(pose=Pose(position=Point(x=float(p[0]), y=float(p[1]), z=0.0), orientation=quat(float(p[2]))), covariance=zero6)
        tw = TwistCov(twist=Twist(linear=Vec3(x=0.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0)), covariance=zero6)
        return Odometry(header=Header(stamp=st, frame_id=frame), child_frame_id=child, pose=pose, twist=tw)

    def tf_msg(st, parent, child, x, y, yaw):
        tr = Transform(translation=Vec3(x=float(x), y=float(y), z=0.0), rotation=quat(float(yaw)))
        return TFMessage(transforms=[TStamped(header=Header(stamp=st, frame_id=parent), child_frame_id=child, transform=tr)])

    t0 = float(ds.t[0])
    if t0 < 0:
        raise DatasetError(f"{ds.name}: negative timestamps cannot be written to a ROS bag")
    base_t = 0.0
    with Writer(out, version=8, storage_plugin=plugin) as w:
        def conn(topic, typ):
            return w.add_connection(topic, typ, typestore=ts)

        c_scan, c_odom, c_tf = conn("/scan", SCAN_TYPE), conn("/odom", ODOM_TYPE), conn("/tf", TF_TYPE)
        c_static, c_clock = conn("/tf_static", TF_TYPE), conn("/clock", "rosgraph_msgs/msg/Clock")
        c_gt = conn("/ground_truth", ODOM_TYPE) if ds.has_ground_truth else None
        st, ns = stamp(t0 + base_t)
        w.write(c_static, ns, ts.serialize_cdr(tf_msg(st, "base_link", "laser", 0.0, 0.0, 0.0), TF_TYPE))
        for k in range(len(ds)):
            st, ns = stamp(float(ds.t[k]) + base_t)
            w.write(c_clock, ns, ts.serialize_cdr(Clock(clock=st), "rosgraph_msgs/msg/Clock"))
            o = ds.odom[k]
            w.write(c_odom, ns, ts.serialize_cdr(odom_msg(st, "odom", "base_link", o), ODOM_TYPE))
            w.write(c_tf, ns, ts.serialize_cdr(tf_msg(st, "odom", "base_link", *o), TF_TYPE))
            ang = ds.scan_angles(k)  # each scan its own geometry
            inc = float(ang[1] - ang[0]) if len(ang) > 1 else 0.0
            r = np.asarray(ds.scan_ranges(k), np.float32)
            r = np.where(r >= lid.max_range, np.float32(np.inf), r)  # REP 117: no return is +inf
            scan = LaserScan(header=Header(stamp=st, frame_id="laser"), angle_min=float(ang[0]), angle_max=float(ang[-1]),
                             angle_increment=inc, time_increment=0.0, scan_time=0.0, range_min=float(lid.min_range),
                             range_max=float(lid.max_range), ranges=r, intensities=np.zeros(0, np.float32))
            w.write(c_scan, ns, ts.serialize_cdr(scan, SCAN_TYPE))
            if c_gt is not None:
                w.write(c_gt, ns, ts.serialize_cdr(odom_msg(st, "map", "base_link", ds.gt[k]), ODOM_TYPE))
    return out


def read_bag_trajectory(path, frame: str = "map", base: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory a SLAM system published into a bag: the pose of the base in ``frame`` from
    ``/tf``, composing ``map -> odom`` (the latest one at or before each stamp) with ``odom -> base``
    when the system publishes the correction (slam_toolbox, Cartographer, the GMapping node), or
    ``map -> base`` directly; or, when there is no such transform, the ``/ground_truth`` topic.
    Returns (t (N,), poses (N, 3))."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise DatasetError(located(path, None, "bag not found"))
    tf, gt_t, gt_p = [], [], []
    with read_errors(path, "bag", parser_errors=True), AnyReader([_bag_root(path)]) as reader:
        use = [c for c in reader.connections if (c.msgtype == TF_TYPE and not c.topic.endswith("tf_static"))
               or (c.topic == GT_TOPIC and c.msgtype == ODOM_TYPE)]
        for conn, _t, raw in reader.messages(connections=use):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == ODOM_TYPE:
                gt_t.append(_stamp(msg))
                gt_p.append((msg.pose.pose.position.x, msg.pose.pose.position.y, _yaw(msg.pose.pose.orientation)))
                continue
            tf.extend(_transforms(msg))
    direct = [x for x in tf if x[1] == frame and (base is None or x[2] == base) and x[2] != "odom"]
    corr = [x for x in tf if x[1] == frame and x[2] == "odom"]
    odo = [x for x in tf if x[1] == "odom" and (base is None or x[2] == base)]
    if corr and odo:
        ct = np.array([x[0] for x in corr])
        cp = np.array([x[3:] for x in corr], float)
        out_t, out_p = [], []
        for x in odo:
            k = int(np.searchsorted(ct, x[0], side="right")) - 1
            if k < 0:
                continue  # before the first correction
            out_t.append(x[0])
            out_p.append(se2_compose(cp[k], np.array(x[3:], float)))
        if out_t:
            return np.array(out_t), np.array(out_p)
    if direct:
        return np.array([x[0] for x in direct]), np.array([x[3:] for x in direct], float)
    if gt_t:
        return np.array(gt_t), np.array(gt_p, float)
    raise DatasetError(located(path, "/tf", f"no {frame} -> base transform (nor {frame} -> odom with odom -> base) "
                                            f"and no {GT_TOPIC} topic: no trajectory to score"))
