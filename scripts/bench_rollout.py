"""Benchmark of the differentiable rollout; prints one JSON object as its last line.

Timed on a 2D pentagon mission with three reorganizations (new leaders and a relabelling by a
symmetry), the follower law, and a forest of cylinders entering the objective:

* ``jax_fwd_s``: the jit-compiled rollout and its full objective (float64), median of repeats.
* ``jax_value_and_grad_s``: objective and its gradient with respect to the shape keyframes,
  waypoint times and switch times, with smoothed switches (float64).
* ``numpy_fwd_s``: a plain NumPy loop over the steps of the same model
  (``rhf_opt.simulation.dynamics`` on NumPy arrays, the follower map from the NumPy stress code)
  plus the same objective terms. It integrates the references that rhf_opt computes once, and
  their cost is not counted: the speedup is conservative. The two trajectories are compared.
* ``vmap_*``: many perturbed missions (initial errors) in one batch-last call, float32
  (``evaluate_batch``'s dtype option), forward and gradient of the summed objective, scored
  inside the loop (``rhf_opt.score.batch_scores``: no trajectories stored), the batch sharded over the
  local devices (``runtime.configure`` makes one per core) as ``evaluate_batch`` does.
* ``batch_4096_*``: the same for 4096 missions (``--large``), each call in a fresh process after its
  compilation: seconds and the process's peak resident memory (``ru_maxrss``).
* ``devices``: the local JAX devices the batch could use.
* ``one_thread_jax_fwd_s``, ``one_thread_jax_value_and_grad_s``: the first two again, in a fresh
  process set up by ``runtime.configure(threads=1)`` (one XLA device, one intra-op thread; what
  a process running one rollout at a time in a loop of its own may choose).
* ``grad_fd_max_rel_err``: largest relative gap between the gradient and central differences.
* ``scaling``: forward time for 5, 20, 50 and 100 agents (``--sizes``; random shapes, 3 leaders).

    python scripts/bench_rollout.py [--quick] [--threads N] [--batch B] [--large B] [--sizes N ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import time

from rhf_opt import runtime


def _threads_arg() -> int | None:
    """``--threads N`` (or ``--threads=N``) from the command line, read before JAX starts."""
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    pre.add_argument("--threads", type=_positive_int, default=None)
    return pre.parse_known_args()[0].threads


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


runtime.configure(threads=_threads_arg())

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from rhf_opt import Formation, best_leader_set, viable_role_permutations
from rhf_opt.errors import MissionError
from rhf_opt.mission import config, mission_from_dict, scene
from rhf_opt.plan import as_arrays, check_plan, initial_plan, references
from rhf_opt.score import context
from rhf_opt.score import objective as weighted_terms
from rhf_opt.score._batch import batch_scores
from rhf_opt.score._objective import objective_terms, total
from rhf_opt.simulation import dynamics, run_rollout


def bench_mission(steps: int, nominal=None, n_leaders=3):
    route = [[0.0, 0.0], [12.0, 0.0], [18.0, 8.0], [10.0, 16.0], [0.0, 14.0]]
    data = {
        "name": "bench",
        "formation": {"shape": "pentagon", "size": 1.2, "rotate_deg": 90.0, "leaders": n_leaders},
        "time": {"dt": 0.01, "horizon": steps * 0.01},
        "route": {"waypoints": route, "speed": 1.5},
        "reorganization": {"max": 3, "switch_times": [8.0, 16.0, 26.0]},
        "obstacles": [{"type": "cylinder", "center": [c, 5.0], "radius": 0.4} for c in (4.0, 8.0, 14.0)],
        "objective": {"front": 1.0, "path_length_std": 1.0},
    }
    if nominal is not None:
        data["formation"] = {"nominal": np.asarray(nominal).tolist(), "leaders": n_leaders}
    return mission_from_dict(data)


def bench_plan(m):
    if m.n == 5:
        perms = viable_role_permutations(m.nominal)
        # a relabelling by the rotation symmetry at the second turn (a reflection is refused)
        return check_plan(
            m,
            initial_plan(
                m, leaders=[[0, 1, 4], [1, 2, 3], [0, 2, 3], [2, 3, 4]], perms=[perms[0], perms[0], perms[3], perms[3]]
            ),
        )
    # the scaling shapes: three leaders far apart (a well-conditioned follower map), in each of
    # the four segments
    lead = list(best_leader_set(m.nominal, 3, np.linalg.norm(m.nominal - m.nominal.mean(0), axis=1)))
    return check_plan(m, initial_plan(m, leaders=[lead] * 4, perms=[list(range(m.n))] * 4))


def median_s(fn, *args, repeats=10):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def numpy_rollout(m, plan, prep):
    """The model as a plain per-step NumPy loop: the agent model's functions
    (``rhf_opt.simulation.dynamics``) on NumPy arrays, follower maps from the NumPy stress code."""
    g, veh, dt = m.gains, m.vehicle, m.dt
    segs = []
    for lead, perm in zip(plan.leaders, plan.perms):
        f = Formation.create(m.nominal, lead.tolist(), perm.tolist())
        segs.append((list(f.leaders), list(f.followers), f.follower_map))
    p_ref, v_ref, a_ref = (np.asarray(x) for x in (prep.p_ref, prep.v_ref, prep.a_ref))
    seg = np.asarray(prep.seg)
    p, v = p_ref[0].copy(), np.zeros_like(p_ref[0])
    out = [p.copy()]
    for j in range(m.steps):
        lead, fol, w = segs[seg[j]]
        a = dynamics.leader_command(p, v, p_ref[j], v_ref[j], a_ref[j], g.kp_leader, g.kv_leader, veh.max_accel)
        target = np.concatenate([w @ p[lead], w @ v[lead], w @ a[lead]], axis=1)
        a[fol] = dynamics.follower_command(p[fol], v[fol], target, g.kp_follower, g.kv_follower, veh.max_accel)
        p, v = dynamics.plant_step(p, v, a, dt, veh.max_speed, veh.max_accel)
        out.append(p.copy())
    pos = np.array(out)
    # the same objective terms, in NumPy
    lengths = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(0)
    cyl = m.environment.cylinders
    gap = np.min(np.linalg.norm(pos[..., None, :2] - cyl[:, :2], axis=-1) - cyl[:, 2], -1) - veh.radius
    iu = np.triu_indices(m.n, 1)
    pair = np.linalg.norm(pos[:: max(1, m.steps // 400), iu[0]] - pos[:: max(1, m.steps // 400), iu[1]], axis=-1)
    objective = (
        (lengths.max() - lengths.min())
        + lengths.std()
        + 100 * np.mean(np.maximum(0.1 - gap, 0) ** 2)
        + 100 * np.mean(np.maximum(2 * veh.radius + 0.1 - pair, 0) ** 2)
    )
    return pos, objective


def loss_fn(m, smoothing=None):
    ctx = context(m)
    w = dict(m.weights)

    def loss(plan, free):
        plan = dataclasses.replace(plan, shape_keys=free[0], waypoint_times=free[1], switch_times=free[2])
        traj = run_rollout(ctx.cfg, ctx.scene, plan, smoothing)
        return total(w, objective_terms(ctx, w, plan, traj))

    return loss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats (the issue's settings)")
    parser.add_argument(
        "--steps",
        type=_positive_int,
        default=4000,
        help="time steps of 0.01 s (default 4000); the bench route needs about 3700",
    )
    parser.add_argument("--batch", type=_positive_int, default=256)
    parser.add_argument("--large", type=_positive_int, default=4096, help="the large batch, timed in fresh processes")
    parser.add_argument(
        "--sizes", type=_positive_int, nargs="+", default=[5, 20, 50, 100], help="agents of the scaling"
    )
    parser.add_argument(
        "--threads",
        type=_positive_int,
        default=None,
        help="set the process up with runtime.configure(threads=N) (default: one device per core)",
    )
    parser.add_argument("--only", choices=("fwd", "grad", "single"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    steps, batch = args.steps, args.batch
    try:
        m = bench_mission(steps)
    except MissionError as e:  # a horizon too short for the bench route: say so, not a traceback
        parser.error(f"--steps {steps}: {e}")
    if batch % jax.device_count():  # the batch is split evenly over the devices
        parser.error(f"--batch {batch}: must be a multiple of the {jax.device_count()} local devices")
    repeats = 10 if args.quick else 30
    if args.only in ("fwd", "grad"):
        return only(m, batch, args.only)

    plan = bench_plan(m)
    dplan, free = as_arrays(plan), _free(plan)
    fwd, vg = jax.jit(loss_fn(m)), jax.jit(jax.value_and_grad(loss_fn(m, smoothing=0.1), argnums=1))
    jax_fwd = median_s(fwd, dplan, free, repeats=repeats)
    jax_vg = median_s(vg, dplan, free, repeats=repeats)
    if args.only == "single":  # the one-thread child
        return print(json.dumps({"jax_fwd_s": jax_fwd, "jax_value_and_grad_s": jax_vg}))
    one_thread = _in_subprocess(steps, batch, "single", ["--threads", "1"] + (["--quick"] if args.quick else []))

    cfg, sc = config(m), scene(m)
    prep = jax.jit(lambda p: references(cfg, sc, p))(dplan)
    t = time.perf_counter()
    np_pos, np_obj = numpy_rollout(m, plan, prep)
    numpy_fwd = time.perf_counter() - t
    traj = jax.jit(lambda p: run_rollout(cfg, sc, p))(dplan)
    traj_gap = float(np.abs(np.asarray(traj.positions) - np_pos).max())

    # gradient against central differences (float64, smoothed switches). Waypoint times are
    # nudged off the time grid: a grid point exactly on a route knot is a kink of the velocity
    # reference with respect to that knot's time, where a central difference averages the two
    # one-sided derivatives.
    loss = jax.jit(loss_fn(m, smoothing=0.1))
    free = (free[0], free[1] + 0.00317 * jnp.arange(free[1].shape[0]), free[2])
    _, grads = vg(dplan, free)
    rel = []
    for part, idx, h in [(0, (1, 0, 0), 1e-5), (0, (2, 1, 0), 1e-5), (1, (2,), 1e-5), (2, (1,), 1e-6)]:
        e = [jnp.zeros_like(x) for x in free]
        e[part] = e[part].at[idx].set(h)
        plus = tuple(x + y for x, y in zip(free, e))
        minus = tuple(x - y for x, y in zip(free, e))
        fd = float((loss(dplan, plus) - loss(dplan, minus)) / (2 * h))
        rel.append(abs(float(grads[part][idx]) - fd) / max(abs(fd), 1e-9))

    # batched: many perturbed missions, float32, streamed scoring (rhf_opt.score.batch_scores)
    batch_objective, keys, errors = batched_objective(m, plan, batch)
    vfwd = median_s(jax.jit(batch_objective), keys, errors, repeats=max(3, repeats // 3))
    vgrad = median_s(jax.jit(jax.grad(batch_objective)), keys, errors, repeats=max(3, repeats // 3))
    agent_steps = batch * m.n * steps
    large = {mode: _in_subprocess(steps, args.large, mode) for mode in ("fwd", "grad")}

    scaling = {}
    rng = np.random.default_rng(1)
    for n in args.sizes:
        nominal = None if n == 5 else _jittered_grid(rng, n)
        mn = bench_mission(steps, nominal)
        scaling[str(n)] = median_s(
            jax.jit(loss_fn(mn)),
            as_arrays(bench_plan(mn)),
            free if n == 5 else _free(bench_plan(mn)),
            repeats=max(3, repeats // 3),
        )

    out = {
        "agents": m.n,
        "steps": steps,
        "numpy_fwd_s": numpy_fwd,
        "jax_fwd_s": jax_fwd,
        "jax_value_and_grad_s": jax_vg,
        "speedup_fwd_vs_numpy": numpy_fwd / jax_fwd,
        "numpy_vs_jax_max_position_gap_m": traj_gap,
        "numpy_objective": float(np_obj),
        "vmap_batch": batch,
        "vmap_dtype": "float32",
        "vmap_fwd_s": vfwd,
        "vmap_grad_s": vgrad,
        "vmap_fwd_agent_steps_per_s": agent_steps / vfwd,
        "vmap_grad_agent_steps_per_s": agent_steps / vgrad,
        f"batch_{args.large}_fwd_s": large["fwd"]["s"],
        f"batch_{args.large}_grad_s": large["grad"]["s"],
        f"batch_{args.large}_peak_rss_gb": large["fwd"]["peak_rss_gb"],
        f"batch_{args.large}_grad_peak_rss_gb": large["grad"]["peak_rss_gb"],
        "grad_fd_max_rel_err": max(rel),
        "scaling": scaling,
        "device": str(jax.devices()[0]),
        "devices": len(jax.devices()),
        "one_thread_jax_fwd_s": one_thread["jax_fwd_s"],
        "one_thread_jax_value_and_grad_s": one_thread["jax_value_and_grad_s"],
    }
    print(json.dumps(out))


def batched_objective(m, plan, batch):
    """The summed objective of ``batch`` perturbed missions (initial errors), float32, as a
    function of the shape keyframes, sharded over the local devices; and its arguments."""
    f32 = jnp.float32
    ctx32 = context(m, f32)  # floating leaves in float32; index arrays keep their integer type
    plan32 = as_arrays(plan, f32)
    w = weighted_terms(m, f32)
    errors = jnp.asarray(np.random.default_rng(0).normal(scale=0.05, size=(batch, m.n, m.d)), f32)

    def local(keys, errs):
        p = dataclasses.replace(plan32, shape_keys=keys)
        return batch_scores(ctx32, w, p, plan_axis=None, initial_error=errs)["objective"]

    # as evaluate_batch: each local device scores its own slice of the batch
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    sharded = jax.shard_map(local, mesh=mesh, in_specs=(P(), P("batch")), out_specs=P("batch"), check_vma=False)

    def objective(keys, errs):
        return jnp.sum(sharded(keys, errs))

    return objective, plan32.shape_keys, jax.device_put(errors, NamedSharding(mesh, P("batch")))


def _in_subprocess(steps, batch, mode, extra=()):
    """Time ``mode`` in a fresh process: one batched call (forward or gradient, after its
    compilation), whose peak resident memory is then that call's own, or the single rollout."""
    env = dict(os.environ)
    if "--threads" in extra:  # this process's device count (configure wrote it) is not the child's
        env.pop(runtime.XLA_THREADS_ENV, None)
        env["XLA_FLAGS"] = " ".join(
            f for f in env.get("XLA_FLAGS", "").split() if not f.startswith(runtime.HOST_DEVICES)
        )
    out = subprocess.run(
        [sys.executable, __file__, "--steps", str(steps), "--batch", str(batch), "--only", mode, *extra],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def only(m, batch, mode):
    objective, keys, errors = batched_objective(m, bench_plan(m), batch)
    fn = jax.jit(objective if mode == "fwd" else jax.grad(objective))
    seconds = median_s(fn, keys, errors, repeats=2)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux
    print(json.dumps({"s": seconds, "peak_rss_gb": peak}))


def _jittered_grid(rng, n):
    """n slots on a unit grid, each moved up to 0.2 m (random shapes whose bodies fit)."""
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    return grid - grid.mean(0) + rng.uniform(-0.2, 0.2, size=(n, 2))


def _free(plan):
    d = as_arrays(plan)
    return (d.shape_keys, d.waypoint_times, d.switch_times)


if __name__ == "__main__":
    main()
