import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from rhf_opt import Formation, named_shape
from rhf_opt.errors import MissionError
from rhf_opt.flight import Draws, FlightSettings, simulate
from rhf_opt.flight._closed_loop import follower_references, observe_gust
from rhf_opt.flight.control import LinearMPC, OSQPSettings
from rhf_opt.mission import Disturbance, mission_from_dict
from rhf_opt.mission._disturbance import initial_offsets
from rhf_opt.plan import initial_plan, planned_start
from rhf_opt.simulation import rollout


def test_qp_step_matches_dense_kkt_solution():
    n, d, N, dt = 2, 2, 8, 0.1
    mpc = LinearMPC(n, d, dt, N, max_speed=50.0, max_accel=50.0)  # boxes inactive
    rng = np.random.default_rng(0)
    p, v = rng.normal(size=(n, d)), 0.1 * rng.normal(size=(n, d))
    p_ref = p[None] + 0.05 * np.arange(N + 1)[:, None, None] * np.array([1.0, 0.5])
    v_ref = np.broadcast_to(np.array([0.5, 0.25]), (N + 1, n, d)).copy()
    u, ok = mpc(p, v, p_ref, v_ref, None)
    assert ok
    # dense reference: equality-constrained QP by its KKT system
    a1 = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
    b1 = np.vstack([0.5 * dt**2 * np.eye(d), dt * np.eye(d)])
    ad, bd = np.kron(np.eye(n), a1), np.kron(np.eye(n), b1)
    nx, nu = 2 * d * n, d * n
    qx = np.kron(np.eye(n), np.diag([100.0] * d + [10.0] * d))
    nz = (N + 1) * nx + N * nu
    P = sp.block_diag([np.kron(np.eye(N + 1), qx), 0.1 * np.eye(N * nu)]).toarray()
    xr = np.concatenate([p_ref, v_ref], -1).reshape(N + 1, nx)
    q = np.concatenate([-(qx @ xr.T).T.reshape(-1), np.zeros(N * nu)])
    A = np.zeros(((N + 1) * nx, nz))
    b = np.zeros((N + 1) * nx)
    A[:nx, :nx] = np.eye(nx)
    b[:nx] = np.concatenate([p, v], -1).reshape(-1)
    for k in range(N):
        r = (k + 1) * nx
        A[r : r + nx, k * nx : (k + 1) * nx] = ad
        A[r : r + nx, (k + 1) * nx : (k + 2) * nx] = -np.eye(nx)
        A[r : r + nx, (N + 1) * nx + k * nu : (N + 1) * nx + (k + 1) * nu] = bd
    kkt = np.block([[P, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    z = np.linalg.solve(kkt, np.concatenate([-q, b]))[:nz]
    u_dense = z[(N + 1) * nx : (N + 1) * nx + nu].reshape(n, d)
    np.testing.assert_allclose(u, u_dense, atol=2e-3)


def test_infeasible_step_falls_back_and_reports():
    mpc = LinearMPC(2, 2, 0.1, 5, max_speed=1.0, max_accel=1.0)
    p = np.zeros((2, 2))
    v = np.array([[3.0, 0.0], [0.0, 3.0]])  # too fast to get under the speed box in one step
    refs = np.zeros((6, 2, 2))
    u, ok = mpc(p, v, refs, refs, None)
    assert not ok
    np.testing.assert_allclose(u, -v / 0.1)  # braking (the loop clips it to max_accel)


def test_follower_targets_come_from_measured_leaders():
    r = named_shape("pentagon")
    f = Formation.create(r, [0, 1, 4])
    p_ref = np.broadcast_to(r, (4, 5, 2)) + np.arange(4)[:, None, None] * np.array([0.1, 0.0])
    v_ref = np.zeros((4, 5, 2))
    meas = r + np.array([0.3, -0.2])  # the whole formation measured shifted
    pr, _, _ = follower_references(f, meas, np.zeros((5, 2)), p_ref, v_ref, np.zeros_like(v_ref))
    np.testing.assert_allclose(pr[:, [0, 1, 4]], p_ref[:, [0, 1, 4]])  # leaders keep the plan
    np.testing.assert_allclose(pr[0, [2, 3]], meas[[2, 3]], atol=1e-12)  # followers: the stress of measured leaders
    np.testing.assert_allclose(pr[3, [2, 3]], meas[[2, 3]] + [0.3, 0.0], atol=1e-12)  # carried by the plan


@pytest.mark.parametrize("controller", ["pd", "osqp", "casadi_rti"])
def test_closed_loop_tracks(small_mission, controller):
    plan = initial_plan(small_mission)
    steps = None if controller != "casadi_rti" else 120
    flight = simulate(
        small_mission,
        plan,
        controller,
        Disturbance(wind=0.2, noise=0.005),
        seed=1,
        settings=FlightSettings(steps=steps),
    )
    assert flight.stats["solver_failures"] == 0
    assert flight.metrics["tracking_err_mean_m"] < 0.1
    assert flight.metrics["collisions"] == 0
    assert {"formation_err_mean_m", "path_length_m"} <= set(flight.metrics)
    assert {"solver_ms_per_drone_median", "solver_ms_per_drone_p95"} <= set(flight.stats)


def test_simulate_rejects_bad_input(small_mission):
    plan = initial_plan(small_mission)
    with pytest.raises(MissionError, match="controller = 'lqr'"):
        simulate(small_mission, plan, "lqr")
    with pytest.raises(MissionError, match="disturbance.wind"):
        simulate(small_mission, plan, "pd", Disturbance(wind=-1.0))


def _runaway(name):
    """A controller that flies every drone off at full acceleration, posing as ``name``."""

    class Runaway:
        def __init__(self, max_accel):
            self.name, self.max_accel = name, max_accel

        def __call__(self, p, v, p_ref, v_ref, a_ref):
            a = np.zeros_like(p)
            a[:, 0] = self.max_accel
            return a, True

    return Runaway


def test_divergence_is_detected_the_fallback_recovers_and_the_flight_still_failed(small_mission, monkeypatch):
    import importlib

    sim = importlib.import_module("rhf_opt.flight._closed_loop")
    real = sim.make_controller

    def make(name, mission, horizon=20):
        if name == "osqp":
            return _runaway("osqp")(mission.vehicle.max_accel)
        return real(name, mission, horizon)

    monkeypatch.setattr(sim, "make_controller", make)
    plan = initial_plan(small_mission)
    flight = sim.simulate(small_mission, plan, "osqp")
    assert flight.stats["divergences"] >= 1
    assert flight.stats["fallbacks"][0]["from"] == "osqp" and flight.stats["fallbacks"][0]["to"] == "pd"
    assert (
        flight.stats["final_controller"] == "pd" and not flight.metrics["ended_off_plan"]
    )  # the PD tracker brought it back
    # and the flight is still a failure: it left its plan on the way
    assert flight.metrics["diverged"] and flight.metrics["left_plan_at_s"] == flight.stats["fallbacks"][0]["time_s"]


def test_a_flight_that_stays_off_its_plan_is_a_failure(small_mission, monkeypatch, tmp_path):
    import importlib

    sim = importlib.import_module("rhf_opt.flight._closed_loop")
    monkeypatch.setattr(
        sim, "make_controller", lambda name, mission, horizon=20: _runaway(name)(mission.vehicle.max_accel)
    )
    flight = sim.simulate(small_mission, initial_plan(small_mission), "osqp")
    assert flight.metrics["diverged"] and flight.metrics["ended_off_plan"] and flight.stats["final_controller"] == "pd"
    assert [f["to"] for f in flight.stats["fallbacks"]] == ["pd"]


def test_osqp_separation_is_restored_from_a_start_inside_the_margin(small_mission):
    """Drone 1 starts 0.3 m from drone 0, inside two radii and the margin: the MPC's separation
    rows push them apart within a few steps, no body touches, and no solve fails."""
    m, plan = small_mission, initial_plan(small_mission)
    start = np.asarray(rollout(m, plan).positions)[0]
    away = start[0] - start[1]
    offset = np.zeros((m.n, m.d))
    offset[1] = away - 0.3 * away / np.linalg.norm(away)
    flight = simulate(m, plan, "osqp", settings=FlightSettings(steps=150), draws=Draws(initial_offset=offset))
    traj = flight.trajectory
    pos = np.asarray(traj.positions) * m.separation_metric
    gap = np.array([pdist(p).min() for p in pos]) - 2 * m.vehicle.radius
    assert gap[0] < m.vehicle.safety_margin  # the start breaks the margin
    assert gap.min() > 0 and flight.metrics["collisions"] == 0  # bodies never touch
    assert np.all(gap[20:] >= m.vehicle.safety_margin)  # restored within 20 steps (0.4 s)
    assert flight.stats["solver_failures"] == 0 and not flight.metrics["diverged"]


def test_a_steady_wind_is_observed_and_compensated(small_mission):
    # a constant 1.5 m/s^2 push along x: plain PD would settle kp-proportionally off the plan
    # (1.5 / kp m); the gust observer learns the push and the drones stay on their references
    m = small_mission
    steps = m.steps
    push = np.zeros((steps, m.n, m.d))
    push[..., 0] = 1.5
    flight = simulate(m, initial_plan(m), "pd", draws=Draws(np.zeros((m.n, m.d)), push))
    traj = flight.trajectory
    err = np.linalg.norm(np.asarray(traj.positions) - np.asarray(traj.references), axis=-1)
    assert err[steps // 2 :].max() < 0.1 * 1.5 / m.gains.kp_leader
    assert not flight.metrics["diverged"]
    est = observe_gust(np.zeros((1, 2)), np.array([[0.1, 0.0]]), np.zeros((1, 2)), 0.1)
    assert est[0, 0] > 0 and est[0, 1] == 0  # a velocity change the model does not explain is read as a gust


def test_a_solver_that_keeps_failing_hands_over(small_mission, monkeypatch):
    # an MPC whose every solve fails (it only brakes) is lost long before its drones are 3 m off
    import importlib

    sim = importlib.import_module("rhf_opt.flight._closed_loop")
    real = sim.make_controller

    class Failing:
        name = "osqp"

        def __call__(self, p, v, p_ref, v_ref, a_ref):
            return -v, False

    monkeypatch.setattr(
        sim,
        "make_controller",
        lambda name, mission, horizon=20: Failing() if name == "osqp" else real(name, mission, horizon),
    )
    flight = sim.simulate(small_mission, initial_plan(small_mission), "osqp")
    first = flight.stats["fallbacks"][0]
    assert first["to"] == "pd" and "failed 5 times in a row" in first["reason"]
    assert first["time_s"] <= 6 * small_mission.dt + 1e-9
    assert flight.stats["solver_failures"] == sim.FAILING_STEPS and not flight.metrics["diverged"]


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 3.0), st.sampled_from([2, 3]))
def test_initial_errors_never_start_a_drone_below_the_floor(seed, scale, d):
    starts = np.random.default_rng(seed).uniform(0.3, 2.0, size=(6, d))
    off = initial_offsets(np.random.default_rng(seed + 1), starts, scale, floor=0.3)
    plain = scale * np.random.default_rng(seed + 1).standard_normal(starts.shape)
    assert np.array_equal(np.abs(off), np.abs(plain))  # the same draws, some mirrored
    if d == 3:
        assert np.all((starts + off)[:, 2] >= 0.3)
    else:
        assert np.array_equal(off, plain)


def test_a_low_3d_start_with_a_large_initial_error_stays_above_the_floor():
    m = mission_from_dict(
        {
            "name": "low",
            "formation": {"shape": "pyramid", "size": 1.0, "leaders": 4},
            "time": {"dt": 0.05, "horizon": 12.0},
            "route": {"waypoints": [[0, 0, 0.6], [6, 0, 0.6]], "speed": 1.0},
            "bounds": {"floor": 0.0},
        }
    )
    flight = simulate(
        m, initial_plan(m), "pd", Disturbance(initial_error=1.0), seed=0, settings=FlightSettings(steps=5)
    )
    traj = flight.trajectory
    plain = planned_start(m, initial_plan(m))[:, 2] + np.random.default_rng(0).standard_normal((m.n, 3))[:, 2]
    assert np.any(plain < 0)  # would start a drone under the floor
    assert np.all(np.asarray(traj.positions)[0, :, 2] >= m.vehicle.radius)


def test_rti_recovers_from_a_one_metre_initial_error_by_itself(small_mission):
    # drones up to ~3 m off their slots: the real-time iteration (convexified, slack on the
    # separation rows, a dynamically consistent first guess) brings them back without handing over
    flight = simulate(
        small_mission,
        initial_plan(small_mission),
        "casadi_rti",
        Disturbance(initial_error=1.0),
        seed=3,
        settings=FlightSettings(steps=300),
    )
    traj = flight.trajectory
    err = np.linalg.norm(np.asarray(traj.positions) - np.asarray(traj.references), axis=-1)
    assert err[0].max() > 3.0  # a hard start
    assert not flight.metrics["diverged"] and flight.stats["fallbacks"] == [] and err[-1].max() < 0.05


def test_osqp_keeps_predicted_altitudes_above_the_floor():
    # a reference under the floor: without the floor rows the prediction follows it down; with
    # them every predicted altitude stays above (soft rows: within a millimetre)
    n, d, N = 2, 3, 10
    p = np.array([[0.0, 0.0, 0.6], [2.0, 0.0, 0.6]])
    v = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    p_ref = np.broadcast_to(np.array([[0.0, 0.0, -1.0], [2.0, 0.0, -1.0]]), (N + 1, n, d)).copy()
    v_ref = np.zeros_like(p_ref)
    for floor, above in ((None, False), (0.3, True)):
        mpc = LinearMPC(n, d, 0.1, N, max_speed=3.0, max_accel=5.0, separation=0.3, floor=floor)
        _, ok = mpc(p, v, p_ref, v_ref, None)
        z = mpc.prev[: (N + 1) * 2 * d * n].reshape(N + 1, n, 2 * d)[1:, :, 2]
        assert ok and bool(np.all(z >= 0.3 - 1e-3)) == above


@pytest.mark.parametrize("split", [False, True])
def test_osqp_leaves_far_pairs_unbounded_and_keeps_near_ones(split):
    mpc = LinearMPC(3, 2, 0.05, 10, 1.9, 3.0, separation=0.4, settings=OSQPSettings(separation_steps=3))
    if split:  # a swarm's rows: one per drone of each pair
        mpc._split = True
        mpc._build(mpc.pairs)
    sides = 2 if split else 1
    rows = slice(mpc.n_eq + mpc.n_box, mpc.n_eq + mpc.n_box + sides * mpc.n_sep * len(mpc.pairs))
    # drones 0 and 1 within reach of each other (0.4 m + what both can fly in 3 steps), 2 far away
    p = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0]])
    ref = np.repeat(p[None], 11, axis=0)
    _, ok = mpc(p, np.zeros_like(p), ref, np.zeros_like(ref), np.zeros_like(ref))
    assert ok
    # a pair's row asks for 0.4 m; split, its two rows (at the predicted midpoint) add up to it
    bounds = mpc.l[rows].reshape(mpc.n_sep, len(mpc.pairs), sides)
    near = [pair == (0, 1) for pair in mpc.pairs]
    assert np.allclose(bounds[:, near].sum(-1), 0.4) and np.all(np.isneginf(bounds[:, np.logical_not(near)]))
    u = mpc.prev[: (mpc.N + 1) * mpc.nx].reshape(mpc.N + 1, 3, 4)[1 : mpc.n_sep + 1, :, :2]
    assert np.all(np.linalg.norm(u[:, 0] - u[:, 1], axis=-1) >= 0.4 - 1e-3)  # the near pair is kept apart


def test_a_swarms_mpc_holds_rows_for_near_pairs_only_and_adds_pairs_as_they_come_near():
    # 30 drones (435 pairs) on a line 2 m apart: rows only for neighbours within watching distance
    n, dt = 30, 0.05
    mpc = LinearMPC(n, 2, dt, 10, 1.9, 3.0, separation=0.4, settings=OSQPSettings(separation_steps=3))
    p = np.stack([2.0 * np.arange(n), np.zeros(n)], -1)
    ref = np.repeat(p[None], 11, axis=0)
    zeros = np.zeros_like(ref)
    _, ok = mpc(p, np.zeros_like(p), ref, zeros, zeros)
    closing = 2 * (1.9 * dt + 0.5 * 3.0 * dt**2)
    assert ok and mpc.pairs == [] and 0.4 + 3 * closing < 2.0  # nobody within watching distance
    # drone 1 moves next to drone 0: that pair gets its rows, and the solve keeps them apart
    p[1] = [0.3, 0.0]
    ref[:, 1] = [0.3, 0.0]
    _, ok = mpc(p, np.zeros_like(p), ref, zeros, zeros)
    assert ok and mpc.pairs == [(0, 1)]
    x = mpc.prev[: (mpc.N + 1) * mpc.nx].reshape(mpc.N + 1, n, 4)[1 : mpc.n_sep + 1, :, :2]
    assert np.linalg.norm(x[-1, 0] - x[-1, 1]) > 0.3 + 1e-3  # pushed apart towards 0.4


def test_ctrl_c_in_the_closed_loop_keeps_the_flight_so_far(monkeypatch):
    import importlib

    from rhf_opt.mission import mission_from_dict
    from rhf_opt.planning import fixed_plan

    m = mission_from_dict(
        {
            "name": "s",
            "formation": {"shape": "triangle", "size": 1.2},
            "time": {"dt": 0.05, "horizon": 10.0},
            "route": {"waypoints": [[0.0, 0.0], [5.0, 0.0]], "speed": 1.0},
        }
    )
    sim = importlib.import_module("rhf_opt.flight._closed_loop")
    real = sim.make_controller

    def interrupting(*args, **kwargs):
        ctrl, calls = real(*args, **kwargs), []

        def step(*a):
            calls.append(1)
            if len(calls) == 40:
                raise KeyboardInterrupt
            return ctrl(*a)

        step.name = ctrl.name
        return step

    monkeypatch.setattr(sim, "make_controller", interrupting)
    flight = sim.simulate(m, fixed_plan(m), "pd")
    traj = flight.trajectory
    assert flight.interrupted_in == "flight" and np.asarray(traj.positions).shape[0] == 40
    with pytest.raises(MissionError, match="steps = 0"):
        sim.simulate(m, fixed_plan(m), "pd", settings=FlightSettings(steps=0))
