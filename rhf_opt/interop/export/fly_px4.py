"""Fly an rhf-opt PX4 export with MAVSDK-Python offboard control (written by ``rhf-opt export --format px4``).

    python fly_px4.py --dry-run                   # check every file, print each drone's first and last setpoint
    python fly_px4.py [--udp-base 14540] [--grpc-base 50051] [--takeoff 2.5] [--drones 0 1 ...]

Drone ``i`` is reached at ``udp://:<udp-base + i>`` (PX4 SITL's multi-vehicle ports) through its
own mavsdk_server on port ``grpc-base + i``. Each drone arms, takes off, flies to its first
setpoint, starts offboard after a second of setpoints there, streams its file's setpoints with
``set_position_velocity_acceleration_ned`` at the export's rate (all drones on one clock), then
lands. The files hold positions in the mission's world frame (NED); each vehicle's local frame
starts where it was spawned, ``spawn_ned`` in export.json (the ground point below its first
setpoint): spawn drone i there (PX4 SITL: ``PX4_GZ_MODEL_POSE`` or the multi-vehicle script's
positions, x east = NED y), or give ``--spawn FILE.json`` with a list of [north, east, down].
Needs ``pip install 'mavsdk>=2,<4'`` (rhf-opt's ``px4`` extra), except for ``--dry-run``.

Before anything flies (and for ``--dry-run``) every setpoint file is checked (fly_checks.py): the
bytes the export wrote and checked, whole rows of finite numbers, the setpoint count export.json
lists, times rising, every position (world NED, as written) inside the export's bounds; a
``--spawn`` file must hold one finite [north, east, down] per drone. Exit codes: 0 done, 2 a file
failed its check or MAVSDK is missing.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fly_checks import FlightFileError, check_position, load_meta, rows  # noqa: E402

HOLD_S = 1.0  # setpoints streamed at the start before offboard begins, and held before landing
COLUMNS = 11  # t, x, y, z, vx, vy, vz, ax, ay, az, yaw


def load(drones):
    """export.json and each chosen drone's checked setpoints (see the module doc)."""
    meta = load_meta(HERE)
    out = []
    for d in meta["drones"]:
        if drones is not None and d["agent"] not in drones:
            continue
        table = rows(HERE, d["file"], meta, COLUMNS)
        if len(table) != d["setpoints"]:
            raise FlightFileError(f"{HERE / d['file']}: {len(table)} setpoints, export.json lists {d['setpoints']}")
        for k, r in enumerate(table):
            if k and not r[0] > table[k - 1][0]:
                raise FlightFileError(f"{HERE / d['file']}: line {k + 2}: t = {r[0]} does not follow {table[k - 1][0]}")
            # world NED as written: the bounds are the mission's ENU box, so compare (east, north, up)
            check_position((r[2], r[1], -r[3]), meta, f"{HERE / d['file']}: line {k + 2}")
        out.append((d, table))
    return meta, out


def spawn_points(path: str, n: int) -> list:
    """A --spawn file: one finite [north, east, down] per drone."""
    try:
        spawns = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise FlightFileError(f"--spawn {path}: cannot read ({exc.strerror})") from None
    except ValueError as exc:
        raise FlightFileError(f"--spawn {path}: not valid JSON ({exc})") from None
    ok = isinstance(spawns, list) and len(spawns) >= n
    ok = ok and all(
        isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in p)
        for p in spawns
    )
    if not ok:
        raise FlightFileError(f"--spawn {path}: expected a list of {n} [north, east, down] points of finite numbers")
    return spawns


def dry_run(meta, drones) -> None:
    print(f"mission {meta['mission']!r}: {len(drones)} drones at {meta['rate_hz']:g} Hz, frame {meta['frame']}")
    for d, table in drones:
        first, last = table[0], table[-1]
        print(f"drone {d['agent']}: {len(table)} setpoints over {last[0]:.2f} s")
        print(
            f"  first t={first[0]:.2f} s  ned=({first[1]:.3f}, {first[2]:.3f}, {first[3]:.3f})  yaw={first[10]:.1f} deg"
        )
        print(f"  last  t={last[0]:.2f} s  ned=({last[1]:.3f}, {last[2]:.3f}, {last[3]:.3f})  yaw={last[10]:.1f} deg")


async def fly_one(d, rows, spawn, args, t_start):
    from mavsdk import System
    from mavsdk.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

    i = d["agent"]
    drone = System(port=args.grpc_base + i)
    await drone.connect(system_address=f"udp://:{args.udp_base + i}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for health in drone.telemetry.health():
        if health.is_local_position_ok:
            break
    sn, se, sd = spawn

    def command(r):
        p = PositionNedYaw(r[1] - sn, r[2] - se, r[3] - sd, r[10])
        return p, VelocityNedYaw(r[4], r[5], r[6], r[10]), AccelerationNed(r[7], r[8], r[9])

    await drone.action.set_takeoff_altitude(args.takeoff)
    await drone.action.arm()
    await drone.action.takeoff()
    await asyncio.sleep(args.takeoff_wait)
    first = command(rows[0])
    await drone.offboard.set_position_velocity_acceleration_ned(*first)
    await drone.offboard.start()
    await asyncio.sleep(args.goto_wait)  # fly to the first setpoint
    while time.monotonic() < t_start:  # every drone starts its file on the same clock
        await drone.offboard.set_position_velocity_acceleration_ned(*first)
        await asyncio.sleep(0.05)
    for r in rows:
        await asyncio.sleep(max(0.0, t_start + r[0] - time.monotonic()))
        await drone.offboard.set_position_velocity_acceleration_ned(*command(r))
    await asyncio.sleep(HOLD_S)
    await drone.offboard.stop()
    await drone.action.land()
    print(f"drone {i}: flown {len(rows)} setpoints, landing")


async def fly(meta, drones, spawns, args):
    t_start = time.monotonic() + args.takeoff_wait + args.goto_wait + 5.0
    await asyncio.gather(
        *(fly_one(d, table, spawns[d["agent"]] if spawns else d["spawn_ned"], args, t_start) for d, table in drones)
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dry-run", action="store_true", help="print each drone's first and last setpoint and exit")
    ap.add_argument("--udp-base", type=int, default=14540, help="drone i listens on udp://:<udp-base + i>")
    ap.add_argument("--grpc-base", type=int, default=50051, help="drone i's mavsdk_server port: grpc-base + i")
    ap.add_argument("--takeoff", type=float, default=2.5, help="take-off height (m)")
    ap.add_argument("--takeoff-wait", type=float, default=8.0, help="seconds allowed for the take-off")
    ap.add_argument("--goto-wait", type=float, default=10.0, help="seconds allowed to reach the first setpoint")
    ap.add_argument("--spawn", default=None, help="JSON list of each drone's spawn point [north, east, down] (m)")
    ap.add_argument("--drones", type=int, nargs="+", default=None, help="fly only these agents")
    args = ap.parse_args()
    try:
        meta, drones = load(None if args.drones is None else set(args.drones))
        spawns = spawn_points(args.spawn, len(meta["drones"])) if args.spawn else None
    except FlightFileError as exc:
        print(f"fly_px4.py: error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        dry_run(meta, drones)
        print(f"every file checked: {len(drones)} setpoint files")
        return 0
    try:
        import mavsdk  # noqa: F401
    except ImportError:
        print("fly_px4.py: error: needs MAVSDK-Python: pip install 'mavsdk>=2,<4'", file=sys.stderr)
        return 2
    asyncio.run(fly(meta, drones, spawns, args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
