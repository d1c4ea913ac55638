"""The discrete search: (role permutation, leader set) at each turn, or no change, by a beam
search whose candidates are scored together in batched hard-switch rollouts."""

from __future__ import annotations

import functools

import numpy as np

from ..geometry._topology import viable_role_permutations
from ..mission._mission import Mission
from ..plan._check import blend_keeps_shape, check_plan
from ..plan._plan import Plan
from ..score._batch import PlanScorer, stack
from ._context import UNBOUNDED, RunContext
from ._schedules import (
    blend_fits,
    candidates,
    fixed_plan,
    per_turn,
    scheduled,
    turn_angle,
    turn_switch_times,
    turn_waypoints,
)


def beam_search(
    mission: Mission,
    seeds: list[Plan],
    *,
    beam: int = 4,
    keep: int = 1,
    scorer: PlanScorer | None = None,
    context: RunContext = UNBOUNDED,
) -> tuple[list[Plan], list]:
    """Choose (permutation, leaders) at each turn, or no change, by beam search over batched hard
    rollouts; returns the ``keep`` best schedules (best first) and a log per stage.

    Candidates per stage: max(``beam``, ``keep``) x (options + 1), options being at most two leader sets per
    symmetry of the shape (linear in n), filtered by :func:`blend_fits`; ``seeds`` (plans with one
    segment per turn) join every stage. ``context.stop()`` turning True raises KeyboardInterrupt between
    stages."""
    turns = turn_waypoints(mission)
    base = per_turn(mission, fixed_plan(mission))
    if not turns:
        return [base], []
    switch = turn_switch_times(mission, base.waypoint_times, turns)
    k_count = len(turns) + 1
    perms = [p for p in viable_role_permutations(mission.nominal) if blend_keeps_shape(mission.nominal, p)]
    options = candidates(mission, perms)
    start = [(tuple(base.perms[0]), tuple(base.leaders[0]))] + [
        (p, lead) for p, lead in options if p == tuple(range(mission.n))
    ]
    legs = np.diff(base.waypoint_times)
    # a blend may take up to half the shorter leg beside its turn (the continuous phase chooses it)
    longest = [0.5 * min(legs[k - 1], legs[k]) for k in turns]
    fits = functools.lru_cache(maxsize=None)(
        lambda a, b, stage: blend_fits(mission, a, b, turn_angle(mission, turns[stage - 1]), longest[stage - 1])
    )

    def make(schedule):
        sched = list(schedule) + [schedule[-1]] * (k_count - len(schedule))
        return scheduled(mission, base, switch, [s[1] for s in sched], [s[0] for s in sched])

    seed_scheds = [
        [(tuple(p), tuple(lead)) for p, lead in zip(s.perms, s.leaders)] for s in seeds if s.n_segments == k_count
    ]
    beams = [[opt] for opt in dict.fromkeys(start)]
    log = []
    width = max(beam, keep)
    scorer = scorer or PlanScorer(mission, width * (len(options) + 1) + len(seed_scheds))
    for stage in range(1, k_count):
        if context.stop():
            raise KeyboardInterrupt
        grown = [b + [opt] for b in beams for opt in [b[-1]] + options if fits(b[-1][0], opt[0], stage)]
        cands = list({tuple(c): c for c in grown + [s[: stage + 1] for s in seed_scheds]}.values())
        scores = scorer(stack([check_plan(mission, make(c)) for c in cands]))["objective"]
        order = np.argsort(scores, kind="stable")
        beams = [cands[i] for i in order[:width]]
        log.append({"stage": stage, "candidates": len(cands), "best_objective": float(scores[order[0]])})
        context.say(f"beam stage {stage}/{k_count - 1}: {len(cands)} candidates, best {scores[order[0]]:.4f}")
    return [make(b) for b in beams[:keep]], log
