"""Fly an rhf-opt Crazyswarm2 export (written by ``rhf-opt export --format crazyswarm2``).

    python fly_crazyswarm2.py --dry-run     # check every file, print each drone's chunk schedule, exit
    ros2 launch crazyflie launch.py &       # the Crazyswarm2 server, with crazyflies.yaml merged
    python fly_crazyswarm2.py [--height 1.0]

Each drone's flight is one or more chunks (export.json's ``"chunks"``), each at most 15 pieces,
so two fit the Crazyflie's 31-piece trajectory memory: chunk k lives in trajectory id
``trajectory_id`` at piece offset ``piece_offset`` (halves 0-14 and 15-29). The script uploads
chunks 0 and 1, takes off, goes to the start, starts chunk 0 of every drone with
``relative=False``, and then, on one clock, starts chunk k at its ``start_s`` and uploads chunk
k + 1 into the half that chunk k - 1 has just freed. Each chunk holds one tail piece past the next chunk's
start, so a start command that comes late continues on the same path instead of jumping.

Before anything flies (and for ``--dry-run``) every chunk file is checked (fly_checks.py): the
bytes the export wrote and checked, whole rows of finite numbers, positive durations, the pieces
export.json lists, and every piece's positions (sampled along it) inside the export's bounds.
Exit codes: 0 done, 2 a file failed its check or crazyflie_py is missing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fly_checks import FlightFileError, check_position, load_meta, rows  # noqa: E402

COLUMNS = 33  # duration, then 8 coefficients for each of x, y, z, yaw
SAMPLES = 8  # positions checked along each piece


def events(meta):
    """(time, agent, chunk) of every chunk start, in time order."""
    out = [(c["start_s"], d["agent"], k) for d in meta["drones"] for k, c in enumerate(d["chunks"])]
    return sorted(out)


def check(meta) -> None:
    """Every chunk of every drone, as the module doc says; raises FlightFileError."""
    for d in meta["drones"]:
        pieces = 0
        for c in d["chunks"]:
            table = rows(HERE, c["file"], meta, COLUMNS)
            if len(table) != c["pieces"]:
                raise FlightFileError(f"{HERE / c['file']}: {len(table)} pieces, export.json lists {c['pieces']}")
            pieces += len(table)
            for k, row in enumerate(table):
                if not row[0] > 0:
                    raise FlightFileError(f"{HERE / c['file']}: line {k + 2}: duration {row[0]} is not positive")
                for j in range(SAMPLES + 1):
                    tau = row[0] * j / SAMPLES
                    p = [_horner(row[1 + 8 * a : 9 + 8 * a], tau) for a in range(3)]
                    check_position(p, meta, f"{HERE / c['file']}: line {k + 2} at {tau:.3f} s")
        if not d["chunks"] or pieces < d["pieces"]:
            raise FlightFileError(
                f"drone {d['agent']}: its chunks hold {pieces} pieces, export.json lists {d['pieces']}"
            )


def _horner(coefficients, tau: float) -> float:
    out = 0.0
    for c in reversed(coefficients):
        out = out * tau + c
    return out


def dry_run(meta) -> None:
    print(f"mission {meta['mission']!r}: {len(meta['drones'])} drones")
    for d in meta["drones"]:
        print(f"drone {d['agent']}: {d['duration_s']:.2f} s, {d['pieces']} pieces in {len(d['chunks'])} chunks")
        for c in d["chunks"]:
            print(
                f"  {c['file']}: start {c['start_s']:.2f} s for {c['duration_s']:.2f} s, {c['pieces']} pieces, "
                f"id {c['trajectory_id']} offset {c['piece_offset']}"
            )


def fly(meta, height: float) -> None:
    from crazyflie_py import Crazyswarm
    from crazyflie_py.uav_trajectory import Trajectory

    swarm = Crazyswarm()
    clock, cfs = swarm.timeHelper, swarm.allcfs.crazyfliesByName

    def upload(d, k):
        c = d["chunks"][k]
        traj = Trajectory()
        traj.loadcsv(str(HERE / c["file"]))
        cfs[f"cf{d['agent']}"].uploadTrajectory(c["trajectory_id"], c["piece_offset"], traj)

    drones = {d["agent"]: d for d in meta["drones"]}
    for d in drones.values():
        for k in range(min(2, len(d["chunks"]))):
            upload(d, k)
    swarm.allcfs.takeoff(targetHeight=height, duration=3.0)
    clock.sleep(3.5)
    for d in drones.values():  # to the plan's start, in formation
        cfs[f"cf{d['agent']}"].goTo(d["start"], 0.0, 4.0)
    clock.sleep(4.5)
    t0 = clock.time()
    for start, agent, k in events(meta):
        clock.sleep(max(0.0, t0 + start - clock.time()))
        d = drones[agent]
        cfs[f"cf{agent}"].startTrajectory(d["chunks"][k]["trajectory_id"], timescale=1.0, relative=False)
        if k + 1 < len(d["chunks"]) and k >= 1:
            upload(d, k + 1)  # into the half chunk k - 1 used: free now that chunk k flies
    end = max(d["duration_s"] for d in drones.values())
    clock.sleep(max(0.0, t0 + end + 1.0 - clock.time()))
    swarm.allcfs.land(targetHeight=0.04, duration=3.0)
    clock.sleep(3.5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dry-run", action="store_true", help="check every file, print the chunk schedule and exit")
    ap.add_argument("--height", type=float, default=1.0, help="take-off height (m) before going to the start")
    args = ap.parse_args()
    try:
        meta = load_meta(HERE)
        check(meta)
    except FlightFileError as exc:
        print(f"fly_crazyswarm2.py: error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        dry_run(meta)
        print(f"every file checked: {sum(len(d['chunks']) for d in meta['drones'])} chunk files")
        return 0
    try:
        import crazyflie_py  # noqa: F401
    except ImportError:
        print("fly_crazyswarm2.py: error: needs crazyflie_py (Crazyswarm2's Python API, in a sourced ROS 2 workspace)",
              file=sys.stderr)  # fmt: skip
        return 2
    fly(meta, args.height)
    return 0


if __name__ == "__main__":
    sys.exit(main())
