"""A mission's ``[[events]]`` as the closed loop meets them: a loss or dropout flown as a
:class:`~rhf_opt.mission.Failure`, obstacles handed to the controllers from the time they are
found, and the record of what happened when (metrics.json ``"events"``).

Without re-planning the plan is flown as it was made: a found obstacle is met by the MPC alone
(its rows hold the obstacles known at each step), a moved waypoint is missed, a loss is answered
by the survivors' reorganization. The flight is judged against everything the events reveal
(:attr:`rhf_opt.Mission.truth`).
"""

from __future__ import annotations

import numpy as np

from ..errors import MissionError
from ..mission._environment import obstacle_distances
from ..mission._mission import Failure, Mission
from ..plan._plan import Plan, segment_at
from ._failures import detection_time


def event_failure(mission: Mission, plan: Plan) -> Failure | None:
    """The mission's loss or dropout event as a :class:`Failure` (a loss is a ``leader`` failure
    when the agent leads the segment in force at its time, else a ``follower`` one), or None."""
    for e in mission.events:
        if e.kind == "dropout":
            return Failure("dropout", e.agent, e.time, e.duration)
        if e.kind == "loss":
            k = min(segment_at(np.asarray(plan.switch_times), e.time), plan.n_segments - 1)
            kind = "leader" if e.agent in np.asarray(plan.leaders)[k] else "follower"
            return Failure(kind, e.agent, e.time)
    return None


def check_found_obstacles(mission: Mission, p_ref: np.ndarray) -> None:
    """Refuse an obstacle event whose obstacle stands on a drone's planned position at its time
    (no controller could avoid it): one line naming the event."""
    for i, e in enumerate(mission.events):
        if e.kind != "obstacle":
            continue
        k = min(int(np.ceil(e.time / mission.dt - 1e-9)), p_ref.shape[0] - 1)
        env = mission.known_at(e.time).environment
        gap = np.asarray(obstacle_distances(env, p_ref[k])).min(axis=-1) - mission.vehicle.radius
        if np.any(gap < 0):
            j = int(np.argmin(gap))
            raise MissionError(
                f"{mission.source}: events[{i}].obstacle: {e.obstacle} is found at t = {e.time} s on drone {j}'s "
                f"planned position {np.round(p_ref[k, j], 3).tolist()}: no controller can avoid it"
            )


def reveal_steps(mission: Mission) -> list[tuple[int, Mission]]:
    """For each obstacle event's time, the first grid step at or after it and the mission as known
    from then (in time order)."""
    return [(int(np.ceil(r.time / mission.dt - 1e-9)), mission.known_at(r.time)) for r in mission.revealed]


def event_log(mission: Mission, failure: Failure | None) -> list[dict]:
    """metrics.json's ``"events"``: each event with ``detected_s``, when the flight knew of it (a
    loss after the heartbeat timeout, the rest at once)."""
    out = []
    for i, e in enumerate(mission.events):
        detected = detection_time(mission, failure) if e.kind in ("loss", "dropout") and failure else e.time
        own = {k: v for k, v in e.to_dict().items() if k != "time"}
        out.append({"event": i, **own, "time_s": e.time, "detected_s": round(detected, 6)})
    return out
