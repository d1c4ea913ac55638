"""Fly an rhf-opt PX4 export with MAVSDK-Python offboard control (written by ``rhf-opt export --format px4``).

    python fly_px4.py --dry-run                   # read the files, print each drone's first and last setpoint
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
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
HOLD_S = 1.0  # setpoints streamed at the start before offboard begins, and held before landing


def load(drones):
    meta = json.loads((HERE / "export.json").read_text(encoding="utf-8"))
    out = []
    for d in meta["drones"]:
        if drones is not None and d["agent"] not in drones:
            continue
        with open(HERE / d["file"], newline="", encoding="utf-8") as f:
            rows = [[float(x) for x in r] for r in list(csv.reader(f))[1:]]
        out.append((d, rows))
    return meta, out


def dry_run(meta, drones) -> None:
    print(f"mission {meta['mission']!r}: {len(drones)} drones at {meta['rate_hz']:g} Hz, frame {meta['frame']}")
    for d, rows in drones:
        first, last = rows[0], rows[-1]
        print(f"drone {d['agent']}: {len(rows)} setpoints over {last[0]:.2f} s")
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


async def fly(meta, drones, args):
    spawns = json.loads(Path(args.spawn).read_text(encoding="utf-8")) if args.spawn else None
    t_start = time.monotonic() + args.takeoff_wait + args.goto_wait + 5.0
    await asyncio.gather(
        *(fly_one(d, rows, spawns[d["agent"]] if spawns else d["spawn_ned"], args, t_start) for d, rows in drones)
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
    meta, drones = load(None if args.drones is None else set(args.drones))
    if args.dry_run:
        dry_run(meta, drones)
        return 0
    try:
        import mavsdk  # noqa: F401
    except ImportError:
        print("fly_px4.py: needs MAVSDK-Python: pip install 'mavsdk>=2,<4'", file=sys.stderr)
        return 2
    asyncio.run(fly(meta, drones, args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
