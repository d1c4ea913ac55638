"""MCAP export: a run folder as a ROS 2 log that Foxglove opens and ``ros2 bag play`` replays.

One ``<mission>.mcap`` (ROS 2 profile, CDR messages with their schemas, the message
definitions of ROS 2 Humble) holds, in the ``world`` frame (the mission's x east, y north, z up;
a 2D mission at ``altitude``):

* ``/cf<agent>/pose`` (``geometry_msgs/msg/PoseStamped``) at ``rate`` Hz;
* ``/cf<agent>/path`` (``nav_msgs/msg/Path``): the whole path, once at the start;
* ``/formation/markers`` (``visualization_msgs/msg/MarkerArray``) at ``rate`` Hz: the drones
  as spheres (red leaders, blue followers), the current topology's edges (leader-follower
  links, tail to head) as a line list, the obstacles (spheres, cylinders, boxes, hoops as tori
  drawn by line strips);
* ``/map/markers`` (``visualization_msgs/msg/MarkerArray``), once at the start, where the
  mission has maps: each map's points as a POINTS marker.

Log times start at ``start_ns`` (default 0: the plan's t = 0) so that replays line up.
"""

from __future__ import annotations

import io
import math
import time

import numpy as np

from ... import interrupts
from ...errors import MissionError
from ...plan._check import segment_formations
from .._output import Output, atomic_write_bytes, write_json
from .._run_folder import flight_samples, read_run
from ._preflight import check_flight_options, check_record, run_violations, verdict

_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
_POINT = "float64 x\nfloat64 y\nfloat64 z"
_QUAT = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w"
_POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation"
_POSE_STAMPED = "std_msgs/Header header\ngeometry_msgs/Pose pose"
_MARKER = (
    "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
    "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n"
    "bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\n"
    "string mesh_resource\nbool mesh_use_embedded_materials"
)
_DEPS = {
    "std_msgs/Header": _HEADER,
    "builtin_interfaces/Time": _TIME,
    "builtin_interfaces/Duration": _TIME,
    "geometry_msgs/Pose": _POSE,
    "geometry_msgs/Point": _POINT,
    "geometry_msgs/Quaternion": _QUAT,
    "geometry_msgs/Vector3": _POINT,
    "geometry_msgs/PoseStamped": _POSE_STAMPED,
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "visualization_msgs/Marker": _MARKER,
}
SPHERE, CUBE, CYLINDER, LINE_STRIP, LINE_LIST, POINTS = 2, 1, 3, 4, 5, 8
LEADER, FOLLOWER = (0.9, 0.2, 0.15, 1.0), (0.15, 0.4, 0.9, 1.0)
EDGE, OBSTACLE = (0.3, 0.3, 0.3, 0.8), (0.4, 0.6, 0.3, 0.6)


def _msgdef(top: str, *deps: str) -> str:
    """A message definition as rosbag2 stores it: the type's fields, then each dependency."""
    rule = "=" * 80
    return top + "".join(f"\n{rule}\nMSG: {name}\n{_DEPS[name]}" for name in deps)


_GEOMETRY = ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point")
#: The three message types written, with their definitions (ROS 2 Humble's).
SCHEMAS = {
    "geometry_msgs/msg/PoseStamped": _msgdef(_POSE_STAMPED, *_GEOMETRY, "geometry_msgs/Quaternion"),
    "nav_msgs/msg/Path": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
        "geometry_msgs/PoseStamped",
        *_GEOMETRY,
        "geometry_msgs/Quaternion",
    ),
    "visualization_msgs/msg/MarkerArray": _msgdef(
        "visualization_msgs/Marker[] markers",
        "visualization_msgs/Marker",
        *_GEOMETRY,
        "builtin_interfaces/Duration",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3",
        "std_msgs/ColorRGBA",
    ),
}


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _pose(p, frame: str, ns: int) -> dict:
    return {
        "header": {"stamp": _stamp(ns), "frame_id": frame},
        "pose": {"position": _point(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
    }


def _point(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _marker(ns_name, mid, kind, ns, pose=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0), color=EDGE, points=(), yaw=0.0):
    q = {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
    return {
        "header": {"stamp": _stamp(ns), "frame_id": "world"},
        "ns": ns_name,
        "id": int(mid),
        "type": kind,
        "action": 0,
        "pose": {"position": _point(pose), "orientation": q},
        "scale": _point(scale),
        "color": dict(zip("rgba", map(float, color))),
        "lifetime": {"sec": 0, "nanosec": 0},
        "frame_locked": False,
        "points": [_point(p) for p in points],
        "colors": [],
        "text": "",
        "mesh_resource": "",
        "mesh_use_embedded_materials": False,
    }


def _lift(x: np.ndarray, d: int, z: float) -> np.ndarray:
    return np.concatenate([x, [z]]) if d == 2 else x


#: The most points of a map drawn (evenly subsampled, seeded): a marker message stays small.
MAP_POINTS = 50_000


def map_markers(maps, d: int, altitude: float, ns: int) -> list[dict]:
    """Each map as a POINTS marker of up to :data:`MAP_POINTS` of its points (a 2D map at
    ``altitude``)."""
    out = []
    for mid, m in enumerate(maps):
        pts = m.points
        if len(pts) > MAP_POINTS:
            pts = pts[np.random.default_rng(0).choice(len(pts), MAP_POINTS, replace=False)]
        pts = np.column_stack([pts, np.full(len(pts), altitude)]) if d == 2 else pts
        out.append(_marker("maps", mid, POINTS, ns, scale=(0.03, 0.03, 0), color=OBSTACLE, points=pts))
    return out


def obstacle_markers(env, d: int, altitude: float, ns: int) -> list[dict]:
    """The obstacles as markers (a 2D mission's drawn 2 m tall around ``altitude``)."""
    out, mid = [], 0
    for s in env.spheres:
        out.append(_marker("obstacles", mid, SPHERE, ns, _lift(s[:d], d, altitude), [2 * s[d]] * 3, OBSTACLE))
        mid += 1
    for x, y, r, z0, z1 in env.cylinders:
        z0, z1 = (altitude - 1.0, altitude + 1.0) if d == 2 or not np.isfinite(z1 - z0) else (z0, z1)
        out.append(_marker("obstacles", mid, CYLINDER, ns, (x, y, (z0 + z1) / 2), (2 * r, 2 * r, z1 - z0), OBSTACLE))
        mid += 1
    for b in env.boxes:
        size = 2 * b[d : 2 * d]
        size = np.concatenate([size, [2.0]]) if d == 2 else size
        out.append(_marker("obstacles", mid, CUBE, ns, _lift(b[:d], d, altitude), size, OBSTACLE, yaw=float(b[2 * d])))
        mid += 1
    for h in env.hoops:
        c, yaw, ring = _lift(h[:d], d, altitude), float(h[d]), float(h[d + 1])
        # the ring lies in the plane normal to (cos yaw, sin yaw, 0)
        u = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        a = np.linspace(0, 2 * math.pi, 49)
        ring_pts = c + ring * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * np.array([0.0, 0.0, 1.0]))
        out.append(
            _marker("obstacles", mid, LINE_STRIP, ns, scale=(2 * h[d + 2], 0, 0), color=OBSTACLE, points=ring_pts)
        )
        mid += 1
    return out


def export_mcap(
    run_dir, out, *, rate: float = 10.0, altitude: float = 1.0, allow_infeasible: bool = False, force: bool = False
) -> dict:
    """Write ``<mission>.mcap`` and ``export.json`` into ``out`` (see the module's description).

    Args:
        run_dir: a run folder (planned or flown).
        out: output folder (refused if it already holds an export, unless ``force``).
        rate: poses and markers per second, 10 to 100.
        altitude: flight height (m) of a 2D mission.
        allow_infeasible: write a log of an infeasible plan (export.json records it); otherwise
            :class:`rhf_opt.errors.UnsafeExport` names its worst violation and nothing is written.

    Returns:
        The content of ``export.json``: the file, its rate, and each topic's message count.
    """
    from mcap_ros2.writer import Writer

    if not (isinstance(rate, (int, float)) and np.isfinite(rate) and 10 <= rate <= 100):
        raise MissionError(f"rate = {rate!r}: must be from 10 to 100 messages per second")
    check_flight_options(altitude)
    t0 = time.perf_counter()
    run = read_run(run_dir)
    mission, data = run.mission, run.trajectories
    name = f"{mission.name}.mcap"
    check_record(run)
    # a log is not flown: the plan's own check only (a viewer of an infeasible plan passes
    # allow_infeasible, and the record says so)
    record = verdict({"plan": run_violations(run)}, f"export of {run_dir}", allow_infeasible=allow_infeasible)
    with interrupts.stop_requests(), Output(out, (name, "export.json"), force=force, command="export") as out:
        t = data["t"] - data["t"][0]
        pos, _, _ = flight_samples(mission, data, altitude)
        n = pos.shape[1]
        step = max(1, int(round(1.0 / (rate * mission.dt))))
        ticks = np.arange(0, len(t), step)
        forms = segment_formations(mission, run.plan)
        starts = np.asarray(run.plan.switch_times)
        buf = io.BytesIO()
        writer = Writer(buf)
        pose_schema, path_schema, marker_schema = (writer.register_msgdef(k, v) for k, v in SCHEMAS.items())
        obstacles = obstacle_markers(mission.environment, mission.d, altitude, 0)
        if mission.maps:  # once: a marker without a lifetime stays until replaced
            maps = {"markers": map_markers(mission.maps, mission.d, altitude, 0)}
            writer.write_message("/map/markers", marker_schema, maps, 0)
        for i in range(n):
            poses = [_pose(pos[k, i], "world", int(t[k] * 1e9)) for k in ticks]
            writer.write_message(f"/cf{i}/path", path_schema, {"header": poses[0]["header"], "poses": poses}, 0)
        radius = mission.vehicle.radius
        for k in ticks:
            interrupts.check()
            ns = int(round(t[k] * 1e9))
            for i in range(n):
                writer.write_message(f"/cf{i}/pose", pose_schema, _pose(pos[k, i], "world", ns), ns)
            lead = data["leader"][k]
            edges = forms[int(np.searchsorted(starts, t[k], side="right"))].edges
            markers = [
                _marker("drones", i, SPHERE, ns, pos[k, i], [2 * radius] * 3, LEADER if lead[i] else FOLLOWER)
                for i in range(n)
            ]
            pts = [pos[k, j] for e in edges for j in e]
            markers.append(_marker("edges", 0, LINE_LIST, ns, scale=(0.03, 0, 0), color=EDGE, points=pts))
            markers += [{**m, "header": {"stamp": _stamp(ns), "frame_id": "world"}} for m in obstacles]
            writer.write_message("/formation/markers", marker_schema, {"markers": markers}, ns)
        writer.finish()
        counts = {f"/cf{i}/pose": len(ticks) for i in range(n)} | {f"/cf{i}/path": 1 for i in range(n)}
        result = {
            "format": "mcap",
            "mission": mission.name,
            "file": name,
            "frame": "world (x east, y north, z up)",
            "rate_hz": 1.0 / (step * mission.dt),
            "topics": counts | {"/formation/markers": len(ticks)} | ({"/map/markers": 1} if mission.maps else {}),
            "altitude_m": altitude if mission.d == 2 else None,
            **record,
            "bytes": buf.tell(),
            "wall_time_s": time.perf_counter() - t0,
        }
        atomic_write_bytes(out / name, buf.getvalue())
        write_json(out / "export.json", result)
    return result
