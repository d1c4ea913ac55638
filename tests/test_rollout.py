import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt import Formation, runtime, viable_role_permutations
from rhf_opt.errors import MissionError
from rhf_opt.mission import load_mission
from rhf_opt.plan import as_arrays, blend_keeps_shape, initial_plan, plan_references, role_maps
from rhf_opt.score import context, evaluate_batch, metrics, objective_terms, stack, total
from rhf_opt.simulation import rollout, run_rollout

ROOT = Path(__file__).resolve().parents[1]


def test_exp4_followers_track_and_line_works():
    m = load_mission(ROOT / "problems" / "exp4_pentagon.toml")
    plan = initial_plan(m)
    assert plan.leaders.tolist() == [[0, 1, 4], [1, 2, 3], [0, 2, 3], [0, 1, 4]]
    traj = rollout(m, plan)
    met = metrics(m, plan, traj)
    # documented in the README: followers stay within 0.3 m of their stress-localized targets
    assert met["max_formation_error_m"] < 0.3
    assert met["collisions"] == 0 and met["reached_all_waypoints"]
    assert met["det_omega_ff_min"] > 0.99
    # the singular keyframe [[2,0],[0.5,0]] at t = 4 s: the references collapse onto a line
    ref = np.asarray(traj.references)[int(round(4.0 / m.dt))]
    centred = ref - ref.mean(0)
    assert np.linalg.svd(centred, compute_uv=False)[1] < 1e-9
    # no reference jumps at the switch times (re-expression): one step moves < max_speed * dt * 1.5
    steps = np.linalg.norm(np.diff(np.asarray(traj.references), axis=0), axis=-1)
    assert steps.max() < 1.5 * m.vehicle.max_speed * m.dt


def test_role_maps_match_numpy_formation(small_mission):
    m = small_mission
    perms = viable_role_permutations(m.nominal)
    leaders = np.array([[0, 1, 2], [1, 3, 4]])
    perm = np.array([perms[0], perms[3]])
    wn, mask = role_maps(jnp.asarray(m.nominal), jnp.asarray(leaders), jnp.asarray(perm))
    for k in range(2):
        f = Formation.create(m.nominal, leaders[k].tolist(), perm[k].tolist())
        np.testing.assert_allclose(np.asarray(wn[k])[list(f.followers)], f.follower_map, atol=1e-12)
        np.testing.assert_allclose(np.asarray(wn[k])[list(f.leaders)], np.eye(3), atol=1e-12)


def _bench():
    """The rollout benchmark's module (its mission, plan and NumPy loop)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_rollout", ROOT / "scripts" / "bench_rollout.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_rollout_matches_a_per_step_numpy_loop():
    # the benchmark's NumPy baseline on its own mission: the same agent model stepped in NumPy,
    # with follower maps from the NumPy stress code; three reorganizations, one relabelling by
    # a symmetry, 4000 steps
    bench = _bench()
    m = bench.bench_mission(4000)
    plan = bench.bench_plan(m)
    prep = plan_references(m, plan)
    pos, _ = bench.numpy_rollout(m, plan, prep)
    np.testing.assert_allclose(np.asarray(rollout(m, plan).positions), pos, atol=1e-9)


def test_the_benchmark_stops_on_bad_arguments_with_a_message_not_a_traceback(monkeypatch, capsys):
    bench = _bench()
    cases = [
        (["--steps", "1000"], "--steps 1000: .*route.speed: the route is 43.5 m long"),
        (["--threads", "0"], "argument --threads: must be at least 1, got 0"),
    ]
    if jax.device_count() >= 2:  # the batch is split over the devices: an odd one cannot be
        cases.append((["--batch", "257"], "--batch 257: must be a multiple of the [0-9]+ local devices"))
    for args, message in cases:
        monkeypatch.setattr(sys, "argv", ["bench_rollout.py", *args])
        with pytest.raises(SystemExit) as stopped:
            bench.main()
        assert stopped.value.code == 2, args
        assert re.search("bench_rollout.py: error: " + message, capsys.readouterr().err), args


def test_relabelling_keeps_references_continuous(small_mission):
    m = small_mission
    perms = viable_role_permutations(m.nominal)
    plan = initial_plan(m, perms=[perms[0], perms[3], perms[7]], leaders=[[0, 1, 2], [1, 2, 3], [0, 3, 4]])
    traj = rollout(m, plan)
    # a relabelling without re-expression would move references by a slot spacing (1.2 m) in one
    # step; the blended transition moves them by at most a few centimetres per step
    steps = np.linalg.norm(np.diff(np.asarray(traj.references), axis=0), axis=-1)
    assert steps.max() < 0.3
    assert np.asarray(traj.slots)[-1].tolist() == list(perms[7])


def test_batch_matches_single(small_mission):
    m = small_mission
    plan = initial_plan(m)
    errors = np.random.default_rng(0).normal(scale=0.05, size=(3, m.n, m.d))
    out = evaluate_batch(m, plan, initial_errors=errors)
    ctx, w = context(m), dict(m.weights)
    objective = jax.jit(lambda pl, traj: total(w, objective_terms(ctx, w, pl, traj)))
    for b in range(3):
        traj = rollout(m, plan, initial_error=errors[b])
        j = objective(as_arrays(plan), traj)
        np.testing.assert_allclose(out["objective"][b], float(j), rtol=1e-10)
        np.testing.assert_allclose(out["max_formation_error_m"][b], float(traj.formation_error.max()), rtol=1e-10)
    # rotations only: a plan may not relabel by a reflection (its blend would collapse the shape)
    rotations = [q for q in viable_role_permutations(m.nominal) if blend_keeps_shape(m.nominal, q)]
    plans = [plan, initial_plan(m, perms=[rotations[0], rotations[2], rotations[4]])]
    out = evaluate_batch(m, plans)
    traj = rollout(m, plans[1])
    np.testing.assert_allclose(out["max_formation_error_m"][1], float(traj.formation_error.max()), rtol=1e-10)


def _switching_plan(m):
    perms = viable_role_permutations(m.nominal)
    return initial_plan(m, leaders=[[0, 1, 4], [1, 2, 3], [0, 2, 3]], perms=[perms[0], perms[0], perms[3]])


def _loss(m, smoothing):
    ctx, w = context(m), dict(m.weights)

    def loss(keys, switch):
        base = as_arrays(_switching_plan(m))
        plan = dataclasses.replace(base, shape_keys=keys, switch_times=switch)
        traj = run_rollout(ctx.cfg, ctx.scene, plan, smoothing)
        return total(w, objective_terms(ctx, w, plan, traj))

    return loss


def test_gradients_match_central_differences(small_mission):
    m = dataclasses.replace(small_mission, weights={**small_mission.weights, "front": 1.0, "path_length_std": 1.0})
    base = as_arrays(_switching_plan(m))
    loss = jax.jit(_loss(m, 0.1))
    keys = base.shape_keys + 0.05 * jnp.asarray(np.random.default_rng(1).normal(size=base.shape_keys.shape))
    switch = base.switch_times
    gk, gs = jax.grad(loss, argnums=(0, 1))(keys, switch)
    h = 1e-5
    for idx in [(1, 0, 0), (1, 1, 0), (2, 0, 1)]:
        e = jnp.zeros_like(keys).at[idx].set(h)
        fd = (loss(keys + e, switch) - loss(keys - e, switch)) / (2 * h)
        np.testing.assert_allclose(gk[idx], fd, rtol=1e-5, atol=1e-8)
    # The references are C1 but not C2 in a switch time (the smoothstep blend starts where a grid
    # point crosses it), so the central difference converges only linearly in h: use a small h.
    h = 1e-6
    for i in range(2):
        e = jnp.zeros_like(switch).at[i].set(h)
        fd = (loss(keys, switch + e) - loss(keys, switch - e)) / (2 * h)
        np.testing.assert_allclose(gs[i], fd, rtol=2e-3, atol=1e-7)
        assert abs(float(gs[i])) > 1e-6  # the smoothed switch really reaches the switch times


def test_smoothed_switches_converge_to_the_hard_ones():
    # the smoothed rollout blends the neighbouring segments' roles (for gradients in the switch
    # times): as the blend's width shrinks it must become the hard-switch rollout, about linearly.
    # An agent that leads only in a later segment has a tiny positive blended mask long before
    # its switch; it must fly as the follower it is then, not as a leader (on the benchmark's
    # mission that made the gap 0.43 m at every width down to 0.03 s).
    bench = _bench()
    m = bench.bench_mission(4000)
    ctx, plan = context(m), as_arrays(bench.bench_plan(m))
    hard = jax.jit(lambda p: run_rollout(ctx.cfg, ctx.scene, p, None).positions)(plan)
    smoothed = jax.jit(
        lambda p, tau: run_rollout(ctx.cfg, ctx.scene, p, tau).positions
    )  # one compilation for every width
    gaps = [float(jnp.abs(smoothed(plan, tau) - hard).max()) for tau in (0.1, 0.03, 0.01)]
    assert gaps[1] < 0.5 * gaps[0] and gaps[2] < 0.5 * gaps[1], gaps
    assert gaps[2] < 2.0 * 0.01, gaps  # under 2 m per second of blend width


def test_the_compiled_rollout_gradient_calls_no_lapack(small_mission):
    # jaxlib 0.10's batched LAPACK kernels can deadlock XLA:CPU's thread pool when two fits run_rollout
    # them at once (rhf_opt.geometry.spd_solve): the rollout, its objective and their gradient use none
    m = small_mission
    text = (
        jax.jit(jax.value_and_grad(_loss(m, 0.1), argnums=(0, 1)))
        .lower(as_arrays(_switching_plan(m)).shape_keys, as_arrays(_switching_plan(m)).switch_times)
        .compile()
        .as_text()
    )
    calls = [line for line in text.splitlines() if "custom-call(" in line]  # LAPACK is reached by custom calls
    assert not calls, calls[:3]


def test_sharded_path_on_two_cpu_devices():
    code = (
        "import numpy as np, jax\n"
        "from rhf_opt import runtime; runtime.configure()\n"
        "assert len(jax.devices()) == 2, jax.devices()\n"
        "from rhf_opt.mission import mission_from_dict\n"
        "from rhf_opt.score import evaluate_batch\n"
        "from conftest import SMALL_MISSION\n"
        "m = mission_from_dict(SMALL_MISSION)\n"
        "e = np.random.default_rng(0).normal(scale=0.05, size=(5, m.n, m.d))\n"
        "out = evaluate_batch(m, initial_errors=e)\n"
        "ref = evaluate_batch(m, initial_errors=e[:1])\n"
        "assert out['objective'].shape == (5,)\n"
        "np.testing.assert_allclose(out['objective'][0], ref['objective'][0], rtol=1e-10)\n"
        "print('ok')\n"
    )
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        PYTHONPATH=f"{ROOT / 'tests'}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().endswith("ok")


def test_batched_random_forests(small_mission):
    from rhf_opt.mission import Environment, random_forest

    m = small_mission
    envs = [
        dataclasses.replace(
            Environment.empty(2),
            cylinders=random_forest(s, 4, [[1, -3], [6, 4]], keep_clear=m.waypoints, clear_radius=1.5),
        )
        for s in range(3)
    ]
    m_forest = dataclasses.replace(m, environment=envs[0])
    out = evaluate_batch(m_forest, initial_plan(m), environments=stack(envs))
    assert out["min_clearance_m"].shape == (3,) and np.all(np.isfinite(out["min_clearance_m"]))
    assert len(set(np.round(out["min_clearance_m"], 9))) == 3


def test_rollout_input_errors(small_mission):
    m = small_mission
    plan = initial_plan(m)
    with pytest.raises(MissionError, match="switch_smoothing"):
        rollout(m, plan, switch_smoothing=-1.0)
    with pytest.raises(MissionError, match="initial_error: expected shape"):
        rollout(m, plan, initial_error=np.zeros((2, 2)))
    bad = dataclasses.replace(plan, perms=np.array([[0, 1, 2, 3, 4], [1, 0, 2, 3, 4], [0, 1, 2, 3, 4]]))
    with pytest.raises(MissionError, match="segment 1: permutation \\[1, 0, 2, 3, 4\\] is not an affine symmetry"):
        rollout(m, bad)
    bad = dataclasses.replace(plan, leaders=np.array([[0, 1, 2], [0, 1, 2], [0, 1, 1]]))
    with pytest.raises(MissionError, match="segment 2"):
        rollout(m, bad)
    bad = dataclasses.replace(plan, switch_times=np.array([6.0, 3.0]))
    with pytest.raises(MissionError, match="increase strictly"):
        rollout(m, bad)
    with pytest.raises(MissionError, match="nothing is batched"):
        evaluate_batch(m, plan)


def test_a_float32_batch_computes_in_float32(small_mission, monkeypatch):
    # under x64 a stray float64 constant would promote the whole "float32" batch to float64: the
    # compiled batch may hold no float64 array (weak scalar literals are cast where they are used)
    import importlib
    import re

    batch = importlib.import_module("rhf_opt.score._batch")
    real, seen = batch._batched, {}

    def spy(*args):
        seen["hlo"] = real.lower(*args).as_text()
        return real(*args)

    monkeypatch.setattr(batch, "_batched", spy)
    plan = initial_plan(small_mission)
    out = batch.evaluate_batch(small_mission, [plan, plan], dtype=jnp.float32)
    assert out["objective"].dtype == np.float32
    assert re.search(r"tensor<[0-9x]+xf64>", seen["hlo"]) is None


@pytest.mark.parametrize("name", ["paper_sim3d", "hoop"])
def test_streamed_batch_terms_equal_the_materialized_ones(name):
    # every term weighted, smoothed switches, two plans, initial errors and gusts: the terms
    # accumulated inside the loop equal those of the stacked trajectories (float64)
    from rhf_opt.score import Objective, batch_scores
    from rhf_opt.simulation import run_rollout_batch

    m = load_mission(ROOT / "problems" / f"{name}.toml")
    w = {k: 1.0 for k in m.weights}
    ctx = context(m)
    base = initial_plan(m)
    other = dataclasses.replace(base, shape_keys=base.shape_keys * 1.1, waypoint_times=base.waypoint_times * 1.05)
    plans = jax.tree_util.tree_map(jnp.asarray, stack([as_arrays(p) for p in (base, other)]))
    rng = np.random.default_rng(0)
    errors = jnp.asarray(rng.normal(scale=0.1, size=(2, m.n, m.d)))
    gusts = jnp.asarray(rng.normal(scale=0.3, size=(2, m.steps, m.n, m.d)))

    def materialized(keys):
        p = dataclasses.replace(plans, shape_keys=keys)
        trajs = run_rollout_batch(ctx.cfg, ctx.scene, p, True, 0.2, errors, gusts)
        return jax.vmap(lambda pl, tr: objective_terms(ctx, w, pl, tr))(p, trajs)

    def streamed(keys):
        weights = Objective(tuple(w), tuple(jnp.asarray(x) for x in w.values()))
        out = batch_scores(ctx, weights, dataclasses.replace(plans, shape_keys=keys), True, 0.2, errors, gusts)
        return {k[5:]: v for k, v in out.items() if k.startswith("term_")}

    ref, got = jax.jit(materialized)(plans.shape_keys), jax.jit(streamed)(plans.shape_keys)
    assert set(ref) == set(got) == set(w)
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-12, atol=1e-12, err_msg=k)
    # and their gradients (the sums accumulate outside the checkpointed step)
    g_ref = jax.jit(jax.grad(lambda k: total(w, {n: jnp.sum(v) for n, v in materialized(k).items()})))(plans.shape_keys)
    g_got = jax.jit(jax.grad(lambda k: total(w, {n: jnp.sum(v) for n, v in streamed(k).items()})))(plans.shape_keys)
    np.testing.assert_allclose(g_got, g_ref, rtol=1e-9, atol=1e-9)


def test_a_new_weight_value_does_not_recompile_the_batch(small_mission):
    import importlib

    batch = importlib.import_module("rhf_opt.score._batch")
    m = small_mission
    errors = np.random.default_rng(0).normal(scale=0.05, size=(2, m.n, m.d))
    first = evaluate_batch(m, initial_plan(m), initial_errors=errors)
    compiled = batch._batched._cache_size()
    heavier = dataclasses.replace(m, weights={**m.weights, "effort": 2 * m.weights["effort"] + 1.0})
    second = evaluate_batch(heavier, initial_plan(heavier), initial_errors=errors)
    assert batch._batched._cache_size() == compiled
    np.testing.assert_allclose(
        second["objective"] - first["objective"], (m.weights["effort"] + 1.0) * first["term_effort"], rtol=1e-9
    )


def test_plans_of_different_schedules_batch_together(small_mission):
    m = small_mission
    one = initial_plan(m, switch_times=[])
    two = _switching_plan(m)
    out = evaluate_batch(m, [one, two])
    for b, p in enumerate((one, two)):  # padding with switches that change nothing changes nothing
        alone = evaluate_batch(m, [p, p])
        for key in ("objective", "max_formation_error_m", "min_separation_m"):
            np.testing.assert_allclose(out[key][b], alone[key][0], rtol=1e-10, atol=1e-12)
    keys = dataclasses.replace(one, shape_times=one.shape_times[:2], shape_keys=one.shape_keys[:2])
    with pytest.raises(MissionError, match=r"plans\[1\] has 2 shape keyframes"):
        evaluate_batch(m, [one, keys])


def test_missions_that_differ_in_gains_limits_radii_and_weights_share_one_compilation():
    from conftest import SMALL_MISSION

    from rhf_opt.mission import DEFAULT_WEIGHTS, mission_from_dict
    from rhf_opt.planning import _fit as optimizer
    from rhf_opt.score import _batch as batch
    from rhf_opt.simulation import _rollout as scan

    active = next(k for k, v in DEFAULT_WEIGHTS.items() if v > 0)
    other = {
        **SMALL_MISSION,
        "control": {"kp_leader": 3.0, "kv_follower": 5.0},
        "vehicle": {"max_speed": 2.5, "max_accel": 3.5, "radius": 0.09},
        "reorganization": {**SMALL_MISSION["reorganization"], "comm_range": 7.0},
        "objective": {active: 2 * DEFAULT_WEIGHTS[active]},
    }
    missions = [mission_from_dict(SMALL_MISSION), mission_from_dict(other)]
    calls = [
        (scan._run_jit, lambda m: rollout(m, initial_plan(m)).positions),
        (batch._batched, lambda m: evaluate_batch(m, [initial_plan(m)] * 2)["objective"]),
    ]
    for fn, call in calls:
        first = call(missions[0])
        size = fn._cache_size()
        second = call(missions[1])
        assert fn._cache_size() == size, fn  # the second mission found the first's compilation
        assert not np.allclose(np.asarray(first), np.asarray(second))  # and its own numbers mattered
    problems = [optimizer.fit_problem(m, initial_plan(m), optimizer.Options()) for m in missions]
    treedefs = [jax.tree_util.tree_structure(p) for p in problems]
    assert treedefs[0] == treedefs[1]  # the fit's static key: one compiled value-and-gradient for both


def test_the_small_loop_backend_option_is_known_to_this_xla():
    assert runtime.xla_knows(runtime.SMALL_LOOP.split("=")[0]) is True  # else configure() warns
    assert runtime.xla_knows("xla_cpu_no_such_option_anywhere_" + "x" * 8) is False


_DEVICES_AND_POOL = """
import os, jax
from rhf_opt import runtime
runtime.configure(threads={threads})
jax.devices()  # the CPU client, with its thread pools
pool = sum("XLAEigen" in open(f"/proc/self/task/{{t}}/comm").read() for t in os.listdir("/proc/self/task"))
print(len(jax.devices()), pool, runtime.usable_cores())
"""


def _devices_and_pool(threads):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", runtime.XLA_THREADS_ENV)}
    res = subprocess.run(
        [sys.executable, "-c", _DEVICES_AND_POOL.format(threads=threads)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return [int(x) for x in res.stdout.split()]


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts XLA's threads in /proc")
def test_configure_splits_the_cpu_into_one_device_per_core_or_into_the_threads_asked_for():
    devices, pool, cores = _devices_and_pool(None)
    assert devices == cores and pool >= cores
    devices, pool, cores = _devices_and_pool(1)
    assert (devices, pool) == (1, 1)  # one intra-op thread: a single rollout's kernels stay on it


def test_configure_refuses_threads_that_disagree_with_the_users_settings(monkeypatch):
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads must be a positive integer"):
            runtime.configure(threads=bad)
    monkeypatch.setenv("XLA_FLAGS", f"{runtime.HOST_DEVICES}=2")
    with pytest.raises(ValueError, match=r"threads=1 but --xla_force_host_platform_device_count is already set to '2'"):
        runtime.configure(threads=1)
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv(runtime.XLA_THREADS_ENV, "4")
    with pytest.raises(ValueError, match="threads=1 but NPROC is already set to '4'"):
        runtime.configure(threads=1)


def test_the_compilation_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    for off in ("off", "0", "", "False"):
        monkeypatch.setenv(runtime.CACHE_ENV, off)
        assert runtime.compilation_cache_dir() is None
    monkeypatch.setenv(runtime.CACHE_ENV, str(tmp_path / "mine"))
    chosen = runtime.compilation_cache_dir()
    assert os.path.dirname(chosen) == str(tmp_path / "mine")  # in a subdirectory per CPU type
    monkeypatch.delenv(runtime.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert runtime.compilation_cache_dir() == os.path.join(tmp_path, "xdg", "rhf-opt", "jax", os.path.basename(chosen))


def test_a_second_process_loads_its_compilations_from_the_cache_quietly(tmp_path):
    # the CLI's set-up (runtime.configure) keeps compiled programs on disk for the next run_rollout, and
    # XLA's error notice on each load (tuning pseudo-features, same machine) stays off stderr
    code = (
        "from rhf_opt import runtime; runtime.configure()\nimport jax, jax.numpy as jnp\n"
        "print(float(jax.jit(lambda x: jnp.sin(x).sum())(jnp.ones(3))))\n"
    )
    drop = ("JAX_COMPILATION_CACHE_DIR", "TF_CPP_MIN_LOG_LEVEL")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update({"RHF_OPT_COMPILATION_CACHE": str(tmp_path), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"})
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        for _ in range(2)
    ]
    for res in runs:
        assert res.returncode == 0, res.stderr[-3000:]
        assert "cpu_aot_loader" not in res.stderr, res.stderr[-3000:]
    assert runs[0].stdout == runs[1].stdout
    (machine,) = os.listdir(tmp_path)
    assert any(f.endswith("-cache") for f in os.listdir(tmp_path / machine))


_ALIGNED_CYCLES = """
import ctypes, resource, sys
from rhf_opt import runtime
print(runtime.tune_malloc())
libc = ctypes.CDLL(None)
libc.posix_memalign.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_size_t, ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
size = 4 << 20
def cycle():  # what XLA:CPU does with a call's temporaries: an aligned block, written, freed
    p = ctypes.c_void_p()
    assert libc.posix_memalign(ctypes.byref(p), 4096, size) == 0
    ctypes.memset(p, 1, size)
    libc.free(p)
cycle(); cycle()
shares = []
for _ in range(3):  # the fewest of three rounds: pages fault now and then for reasons outside malloc
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        cycle()
    shares.append((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10 / (size / 4096))
print(min(shares))
"""


@pytest.mark.skipif(not runtime.on_glibc(), reason="the malloc tuning is for glibc")
def test_tuned_malloc_reuses_a_freed_aligned_block_instead_of_faulting_it_in_again():
    def pages_faulted_per_cycle(setting):
        env = dict(os.environ, RHF_OPT_MALLOC_TUNING=setting)
        res = subprocess.run(
            [sys.executable, "-c", _ALIGNED_CYCLES], capture_output=True, text=True, env=env, timeout=120
        )
        assert res.returncode == 0, res.stderr[-3000:]
        took, share = res.stdout.split()
        return took, float(share)

    took, tuned = pages_faulted_per_cycle("on")
    assert took == "True" and tuned < 0.05, (took, tuned)
    took, untuned = pages_faulted_per_cycle("off")
    assert took == "False", took
    # glibc's own adaptive threshold maps such a block afresh each time: every page faults again
    assert untuned > 0.5, untuned


@settings(max_examples=20)
@given(st.integers(1, 5), st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_materialize_is_exact_and_stays_a_dot(rows, k, seed):
    from rhf_opt._xla import computed_once

    x = jnp.asarray(np.random.default_rng(seed).normal(scale=1e3, size=(rows, 3, k)))
    np.testing.assert_array_equal(np.asarray(jax.jit(computed_once)(x)), np.asarray(x))
    # the mechanism: XLA keeps the product with the identity as a dot (else nothing is stored)
    assert " dot(" in jax.jit(lambda y: computed_once(jnp.sin(y)) * 2).lower(x).compile().as_text()
