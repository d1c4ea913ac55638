"""Linear MPC of double-integrator drones as one sparse QP solved by OSQP.

Decision vector ``z = [x_0 .. x_N, u_0 .. u_{N-1}]`` with ``x_k`` the stacked states [p, v] of all
drones and ``u_k`` their accelerations. Dynamics are equality rows, speed and acceleration limits
are per-axis boxes at the limits (the box around the norm ball, so a state the plant reached is
never infeasible; the plant enforces the norm), on x_1 .. x_N and u_0 .. u_{N-1}. The matrices are built
once with scipy.sparse; a control step only updates the linear cost, the initial-state bounds and,
when separation is on, the coefficients and bounds of the half-planes
``n_ij . (p_i - p_j) + s_ij >= d_min`` linearized along the previous prediction, or along the
measured positions carried by the planned motion when there is none (on the first
``separation_steps`` steps of the horizon). The rows of a pair now farther apart than the
separation plus twice the distance a drone can fly in those steps are left unbounded (they
cannot bind), and A is updated (and refactored) only on steps where some near pair's direction
has turned by more than a few degrees since its row's normal was set (any unit normal gives a safe
row, so an older one only makes the row slightly stricter). The
slacks ``s >= 0`` carry a large linear and quadratic cost: the QP is feasible from any start
(drones that begin closer than ``d_min`` separate as fast as their limits allow instead of
leaving the solver infeasible). In 3D every predicted altitude stays above the floor the same
way (a soft row per drone and step). OSQP warm-starts from the previous solution. All drones
share one QP: one factorization and one solve per step (measured faster than one QP per drone
for five drones).
"""

from __future__ import annotations

import itertools

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.spatial import cKDTree

#: The separation rows' normals are renewed (A refactored) when a near pair's direction has
#: turned by more than about 2.6 degrees (the cosine) since they were set.
REFRESH_COS = 0.999
#: Up to this many pairs every pair has its rows; a larger swarm's QP holds the rows of the pairs
#: that have come within the separation plus WATCH_STEPS steps of the fastest closing (both
#: drones at full speed and acceleration towards each other), checked by a KD-tree query each
#: step, and is set up again when a new pair comes that near: a pair gets its rows at least
#: WATCH_STEPS steps before it could meet. (Pairs only join: the set grows to the swarm's
#: neighbourhoods, and each set-up is rare.)
ALL_PAIRS_MAX, WATCH_STEPS = 300, 3


class LinearMPC:
    name = "osqp"

    def __init__(
        self,
        n: int,
        d: int,
        dt: float,
        horizon: int,
        max_speed: float,
        max_accel: float,
        q_pos: float = 100.0,
        q_vel: float = 10.0,
        r_acc: float = 0.1,
        separation: float | None = None,
        separation_steps: int = 5,
        slack_cost: tuple[float, float] = (1e3, 1e4),
        floor: float | None = None,
        metric=None,
        clearance=None,
    ):
        self.n, self.d, self.dt, self.N = n, d, dt, horizon
        self.separation = separation
        # separation is measured with the vertical scaled by 1 / downwash (the mission's metric)
        self.metric = np.ones(d) if metric is None else np.asarray(metric, dtype=float)
        # in 3D, every predicted altitude stays above ``floor`` (softly, as the separation)
        self.floor = floor if d == 3 and floor is not None and np.isfinite(floor) else None
        nx, nu = 2 * d * n, d * n
        self.nx, self.nu = nx, nu
        self.clearance = clearance
        self._weights, self._slack_cost, self._limits = (q_pos, q_vel, r_acc), slack_cost, (max_speed, max_accel)
        self.n_sep = min(horizon, separation_steps)
        # how far two drones can close in on each other over those steps (per-axis speed boxes)
        self.reach = 2 * np.sqrt(d) * (max_speed * dt + 0.5 * max_accel * dt**2) * self.n_sep
        # a swarm's rows cover the pairs near meeting, grown as pairs come near (ALL_PAIRS_MAX)
        every = list(itertools.combinations(range(n), 2)) if separation else []
        self._watching = len(every) > ALL_PAIRS_MAX
        self._build([] if self._watching else every)

    def _build(self, pairs) -> None:
        """Set the QP up with separation rows for ``pairs`` (and solve it warm from the previous
        solution's states and inputs, if any)."""
        n, d, dt, horizon, nx, nu = self.n, self.d, self.dt, self.N, self.nx, self.nu
        (q_pos, q_vel, r_acc), slack_cost, (max_speed, max_accel) = self._weights, self._slack_cost, self._limits
        clearance = self.clearance
        # per-drone double integrator, exact for piecewise-constant acceleration
        a1 = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
        b1 = np.vstack([0.5 * dt**2 * np.eye(d), dt * np.eye(d)])
        ad, bd = sp.kron(sp.eye(n), a1), sp.kron(sp.eye(n), b1)
        qx = sp.kron(sp.eye(n), sp.diags([q_pos] * d + [q_vel] * d))
        self.qx = qx
        self.pairs = sorted(pairs)
        n_floor = horizon * n if self.floor is not None else 0
        # obstacles: (distance - required gap, its gradient) at points (m, d), or None
        n_obs = self.n_sep * n if clearance is not None else 0
        # how far one drone can move towards an obstacle over the separation steps
        self.reach_one = self.reach / 2
        n_slack = self.n_sep * len(self.pairs) + n_floor + n_obs
        self.n_z = (horizon + 1) * nx + horizon * nu + n_slack
        p_mat = sp.block_diag(
            [sp.kron(sp.eye(horizon + 1), qx), r_acc * sp.eye(horizon * nu), slack_cost[1] * sp.eye(n_slack)],
            format="csc",
        )
        self.q_slack = np.full(n_slack, slack_cost[0])
        # equality: x0 = x_init; x_{k+1} - A x_k - B u_k = 0
        ax = sp.kron(sp.eye(horizon + 1), -sp.eye(nx)) + sp.kron(sp.eye(horizon + 1, k=-1), ad)
        bu = sp.kron(sp.vstack([sp.csc_matrix((1, horizon)), sp.eye(horizon)]), bd)
        a_eq = sp.hstack([ax, bu, sp.csc_matrix((ax.shape[0], n_slack))])
        # boxes on velocities (x_1 .. x_N: x_0 is the measured state) and accelerations
        vel_sel = sp.kron(sp.eye(n), sp.hstack([sp.csc_matrix((d, d)), sp.eye(d)]))
        skip0 = sp.hstack([sp.csc_matrix((horizon, 1)), sp.eye(horizon)])
        a_box = sp.block_diag([sp.kron(skip0, vel_sel), sp.eye(horizon * nu), sp.csc_matrix((0, n_slack))])
        vbox, abox = max_speed, max_accel
        lo = np.concatenate([np.full(horizon * n * d, -vbox), np.full(horizon * nu, -abox)])
        rows = [a_eq, a_box]
        lows = [np.zeros(a_eq.shape[0]), lo]
        highs = [np.zeros(a_eq.shape[0]), -lo]
        self._pi = np.array([i for i, _ in self.pairs], dtype=int)
        self._pj = np.array([j for _, j in self.pairs], dtype=int)
        n_pair_slack = n_slack - n_floor
        if self.pairs:
            # one row per pair and horizon step k = 1..N over (p_i, p_j); coefficients set per step
            entries_r, entries_c = [], []
            for k in range(1, self.n_sep + 1):
                for r, (i, j) in enumerate(self.pairs):
                    row = (k - 1) * len(self.pairs) + r
                    for agent in (i, j):
                        for c in range(d):
                            entries_r.append(row)
                            entries_c.append(k * nx + agent * 2 * d + c)
            a_sep = sp.hstack(
                [
                    sp.csc_matrix(
                        (np.ones(len(entries_r)), (entries_r, entries_c)),
                        shape=(n_pair_slack, (horizon + 1) * nx + horizon * nu),
                    ),
                    sp.eye(n_pair_slack, n_slack),  # + s_ij
                ]
            )
            rows.append(a_sep)
            lows.append(np.full(n_pair_slack, -np.inf))
            highs.append(np.full(n_pair_slack, np.inf))
        if self.floor is not None:
            # z of drone i at step k = 1..N, plus its slack, above the floor
            z_sel = sp.kron(sp.eye(n), sp.csc_matrix(([1.0], ([0], [d - 1])), shape=(1, 2 * d)))
            a_floor = sp.hstack(
                [
                    sp.kron(skip0, z_sel),
                    sp.csc_matrix((n_floor, horizon * nu)),
                    sp.eye(n_floor, n_slack, k=n_pair_slack),
                ]
            )
            rows.append(a_floor)
            lows.append(np.full(n_floor, self.floor))
            highs.append(np.full(n_floor, np.inf))
        if n_obs:
            # g . p_ik + s >= gap - dist(p_bar) + g . p_bar: drone i at step k = 1..n_sep kept on
            # the free side of the obstacle's tangent plane at its predicted position p_bar
            obs_r = [(k - 1) * n + i for k in range(1, self.n_sep + 1) for i in range(n) for _ in range(d)]
            obs_c = [k * nx + i * 2 * d + c for k in range(1, self.n_sep + 1) for i in range(n) for c in range(d)]
            a_obs = sp.hstack(
                [
                    sp.csc_matrix(
                        (np.ones(len(obs_r)), (obs_r, obs_c)), shape=(n_obs, (horizon + 1) * nx + horizon * nu)
                    ),
                    sp.eye(n_obs, n_slack, k=n_slack - n_obs),
                ]
            )
            self._obs_row0 = sum(r.shape[0] for r in rows)
            rows.append(a_obs)
            lows.append(np.full(n_obs, -np.inf))
            highs.append(np.full(n_obs, np.inf))
        if n_slack:
            rows.append(sp.hstack([sp.csc_matrix((n_slack, (horizon + 1) * nx + horizon * nu)), sp.eye(n_slack)]))
            lows.append(np.zeros(n_slack))  # s >= 0
            highs.append(np.full(n_slack, np.inf))
        a_mat = sp.vstack(rows, format="csc")
        self.l, self.u = np.concatenate(lows), np.concatenate(highs)
        self.n_eq, self.n_box = a_eq.shape[0], a_box.shape[0]
        if self.pairs:
            self._sep_idx = self._locate(a_mat, self.n_eq + self.n_box, entries_r, entries_c)
        if n_obs:
            self._obs_idx = self._locate(a_mat, self._obs_row0, obs_r, obs_c)
        self.solver = osqp.OSQP()
        self.solver.setup(
            p_mat,
            np.zeros(p_mat.shape[0]),
            a_mat,
            self.l,
            self.u,
            warm_starting=True,
            verbose=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=4000,
            polishing=False,
        )
        previous = getattr(self, "prev", None)
        self.prev = None
        if previous is not None:  # the same states and inputs, new slacks at 0
            core = (horizon + 1) * nx + horizon * nu
            self.prev = np.concatenate([previous[:core], np.zeros(self.n_z - core)])
            self.solver.warm_start(x=self.prev)
        self._normal = None  # the separation rows' unit normals in A

    @staticmethod
    def _locate(a_mat, row0, rows, cols):
        """Indices in the CSC data array of the separation coefficients (for update(Ax_idx=...))."""
        idx = []
        for r, c in zip(rows, cols):
            start, end = a_mat.indptr[c], a_mat.indptr[c + 1]
            hit = np.flatnonzero(a_mat.indices[start:end] == row0 + r)
            idx.append(start + int(hit[0]))
        return np.asarray(idx)

    def _obstacle_rows(self, p, pred) -> dict:
        """The obstacle rows' update: bounds (unbounded where a drone cannot reach an obstacle's
        margin within the separation steps) and, when any is near, their coefficients."""
        n, k = self.n, self.n_sep
        now, _ = self.clearance(p)
        near = np.tile(now < self.reach_one, k)
        rows = slice(self._obs_row0, self._obs_row0 + k * n)
        if not near.any():
            self.l[rows] = -np.inf
            return {}
        at = pred[1 : k + 1].reshape(-1, self.d)
        gap, grad = self.clearance(at)
        self.l[rows] = np.where(near, np.einsum("md,md->m", grad, at) - gap, -np.inf)
        return dict(Ax=grad.reshape(-1), Ax_idx=self._obs_idx)

    def _watch(self, p) -> None:
        """Add the rows of every pair that has come within watching distance (see ALL_PAIRS_MAX)."""
        closing = 2 * (self._limits[0] * self.dt + 0.5 * self._limits[1] * self.dt**2)
        near = cKDTree(p * self.metric).query_pairs(self.separation + WATCH_STEPS * closing, output_type="ndarray")
        new = set(map(tuple, near.tolist())) - set(self.pairs)
        if new:
            self._build([*self.pairs, *new])

    def _states(self, p, v):
        return np.concatenate([p, v], axis=-1).reshape(-1)

    def __call__(self, p, v, p_ref, v_ref, a_ref):
        """p, v (n, d); references (N+1, n, d). Returns (accelerations (n, d), solved)."""
        if self._watching:
            self._watch(p)
        n, d, N, nx = self.n, self.d, self.N, self.nx
        x0 = self._states(p, v)
        xr = np.concatenate([p_ref, v_ref], axis=-1).reshape(N + 1, nx)
        q = np.concatenate([-(self.qx @ xr.T).T.reshape(-1), np.zeros(N * self.nu), self.q_slack])
        self.l[:nx] = -x0
        self.u[:nx] = -x0
        update = dict(q=q, l=self.l, u=self.u)
        if self.prev is not None:
            pred = self.prev[: (N + 1) * nx].reshape(N + 1, n, 2 * d)[:, :, :d]
        else:  # the measured positions, carried along the planned motion
            pred = p[None] + (p_ref - p_ref[:1])
        coefficients = []
        if self.pairs:
            ks = slice(1, self.n_sep + 1)
            diff = (pred[ks, self._pi] - pred[ks, self._pj]) * self.metric  # (n_sep, pairs, d), scaled
            dist = np.linalg.norm(diff, axis=-1, keepdims=True)
            # a pair farther apart now than the separation plus what both can fly within the
            # separation steps (at the box's corner speed) cannot break it there: its rows are
            # left unbounded, and while no pair is near, A is not updated (no refactorization)
            near = np.linalg.norm((p[self._pi] - p[self._pj]) * self.metric, axis=-1) < self.separation + self.reach
            rows = slice(self.n_eq + self.n_box, self.n_eq + self.n_box + self.n_sep * len(self.pairs))
            self.l[rows] = np.tile(np.where(near, self.separation, -np.inf), self.n_sep)
            update.update(l=self.l)
            unit = diff / np.maximum(dist, 1e-9)  # (n_sep, pairs, d) in the scaled metric
            # any unit normal n gives a safe row n . W (p_i - p_j) >= d_min (|x| >= n . x): the
            # rows keep their normals, and A is refactored, only when a near pair's direction has
            # turned by more than REFRESH_COS since (a row is then at most 1/REFRESH_COS stricter)
            stale = self._normal is None or np.any(np.sum(unit * self._normal, -1)[:, near] < REFRESH_COS)
            if near.any() and stale:
                self._normal = unit
                normal = unit * self.metric
                coef = np.concatenate([normal, -normal], axis=-1).reshape(-1)  # row order of _sep_idx
                coefficients.append((coef, self._sep_idx))
        if self.clearance is not None:
            obs = self._obstacle_rows(p, pred)
            if obs:
                coefficients.append((obs["Ax"], obs["Ax_idx"]))
            update.update(l=self.l)
        if coefficients:
            update.update(
                Ax=np.concatenate([c for c, _ in coefficients]), Ax_idx=np.concatenate([i for _, i in coefficients])
            )
        self.solver.update(**update)
        res = self.solver.solve(raise_error=False)
        solved = res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        if solved:
            self.prev = res.x
            u0 = res.x[(N + 1) * nx : (N + 1) * nx + self.nu]
            return u0.reshape(n, d), True
        return self.fallback(v), False

    def fallback(self, v):
        """The previous plan's next input (shifted), else braking at the acceleration limit."""
        nx, nu = self.nx, self.nu
        if self.prev is not None:
            u1 = self.prev[(self.N + 1) * nx + nu : (self.N + 1) * nx + 2 * nu].reshape(self.n, self.d)
            self.prev = None  # use a shifted plan once; brake if the next solve fails too
            return u1
        return -v / max(self.dt, 1e-9)
