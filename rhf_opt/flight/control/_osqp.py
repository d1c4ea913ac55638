"""Linear MPC of double-integrator drones as one sparse QP solved by OSQP.

Decision vector ``z = [x_0 .. x_N, u_0 .. u_{N-1}, s]`` with ``x_k`` the stacked states [p, v] of
all drones, ``u_k`` their accelerations and ``s`` the slacks. Dynamics are equality rows, speed
and acceleration limits are per-axis boxes at the limits (the box around the norm ball, so a
state the plant reached is never infeasible; the plant enforces the norm), on x_1 .. x_N and
u_0 .. u_{N-1}. The matrices are built once with scipy.sparse; a control step only updates the
linear cost, the initial-state bounds and, when separation is on, the half-planes
``n_ij . (p_i - p_j) >= d_min`` linearized along the previous prediction (or along the measured
positions carried by the planned motion when there is none) on the first ``separation_steps``
steps of the horizon. In a swarm (over ALL_PAIRS_MAX pairs) each is split at the pair's
predicted midpoint ``m_ij`` into one row per drone, ``n_ij . p_i + s >= n_ij . m_ij + d_min / 2``
and ``-n_ij . p_j + s >= -n_ij . m_ij + d_min / 2``, which add up to the pair's row (a buffered
Voronoi split): no row couples two drones, so the KKT system stays block diagonal per drone and
its factorization grows with n, not with the pairs' coupling (200 drones: the median step 2.2x
faster than with rows over both drones).

The rows of a pair farther apart than the separation plus twice the distance a drone can fly in
those steps are left unbounded (they cannot bind), and A is updated (and refactored) only on
steps where some near pair's direction has turned by more than a few degrees since its row's
normal was set (any unit normal gives a safe row, so an older one only makes the row slightly
stricter). The slacks ``s >= 0`` (one per drone and separation step, shared by its separation
and obstacle rows there; one per drone and step for the floor) carry a large linear and
quadratic cost: the QP is feasible from any start (drones that begin closer than ``d_min``
separate as fast as their limits allow instead of leaving the solver infeasible). In 3D every
predicted altitude stays above the floor the same way. OSQP warm-starts from the previous
solution.
"""

from __future__ import annotations

import itertools

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ._settings import OSQPSettings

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
    """Linear MPC of ``n`` double-integrator drones as one sparse QP (see the module doc); a
    :class:`~rhf_opt.flight.control.Controller`.

    Arguments:
        n, d: drones and dimension.
        dt: the control step (s); horizon: steps predicted.
        max_speed, max_accel: the per-axis boxes (m/s, m/s^2).
        separation: the least distance between two drones' centres (two radii and the margin),
            measured in ``metric`` (the vertical scaled by 1 / downwash); None: no separation rows.
        floor: in 3D, the lowest altitude a centre may plan for (None: no floor rows).
        metric: (d,) scales of the separation's coordinates (default ones).
        clearance: the obstacles: a function of points (m, d) returning their distance less the
            required gap (m,) and its gradient (m, d); None: no obstacle rows.
        settings: weights and solver settings (:class:`OSQPSettings`; default its defaults).
    """

    name = "osqp"

    def __init__(
        self,
        n: int,
        d: int,
        dt: float,
        horizon: int,
        max_speed: float,
        max_accel: float,
        *,
        separation: float | None = None,
        floor: float | None = None,
        metric=None,
        clearance=None,
        settings: OSQPSettings | None = None,
    ):
        settings = OSQPSettings() if settings is None else settings
        self.n, self.d, self.dt, self.N = n, d, dt, horizon
        self.separation = separation
        # separation is measured with the vertical scaled by 1 / downwash (the mission's metric)
        self.metric = np.ones(d) if metric is None else np.asarray(metric, dtype=float)
        # in 3D, every predicted altitude stays above ``floor`` (softly, as the separation)
        self.floor = floor if d == 3 and floor is not None and np.isfinite(floor) else None
        nx, nu = 2 * d * n, d * n
        self.nx, self.nu = nx, nu
        self.clearance = clearance
        self.settings, self._limits = settings, (max_speed, max_accel)
        self.prev = None  # the last solution, which the next step starts from
        self.n_sep = min(horizon, settings.separation_steps)
        # how far two drones can close in on each other over those steps (per-axis speed boxes)
        self.reach = 2 * np.sqrt(d) * (max_speed * dt + 0.5 * max_accel * dt**2) * self.n_sep
        # a swarm's rows cover the pairs near meeting, grown as pairs come near (ALL_PAIRS_MAX)
        every = list(itertools.combinations(range(n), 2)) if separation else []
        self._watching = len(every) > ALL_PAIRS_MAX
        # a swarm's pair rows are split per drone (the KKT system stays block diagonal); a small
        # team keeps the pairs' own rows, which leave both drones free to share the way apart
        self._split = self._watching
        self._build([] if self._watching else every)

    def _build(self, pairs) -> None:
        """Set the QP up with separation rows for ``pairs`` (and solve it warm from the previous
        solution's states and inputs, if any)."""
        n, d, dt, horizon, nx, nu = self.n, self.d, self.dt, self.N, self.nx, self.nu
        q_pos, q_vel, r_acc, slack_cost = (
            self.settings.q_pos,
            self.settings.q_vel,
            self.settings.r_acc,
            self.settings.slack_cost,
        )
        max_speed, max_accel = self._limits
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
        # one slack per drone and separation step, shared by its separation and obstacle rows
        # there (the worst of them is what it pays for), then one per drone and step for the floor
        n_soft = self.n_sep * n if self.pairs or n_obs else 0
        n_slack = n_soft + n_floor
        n_core = (horizon + 1) * nx + horizon * nu
        self.n_z = n_core + n_slack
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
        agents = np.array(self.pairs, dtype=int).reshape(-1, 2)  # (P, 2)
        self._pi, self._pj = agents[:, 0], agents[:, 1]
        ks = np.arange(1, self.n_sep + 1)
        if self.pairs:
            # per pair and horizon step k = 1..n_sep one row over (p_i, p_j), or, split, one over
            # p_i and one over p_j (each drone kept on its side of the pair's shifted bisector):
            # entries in the order (k, pair, side, axis) of the coefficients set per step
            sides = 2 if self._split else 1
            n_rows = sides * self.n_sep * len(self.pairs)
            row = np.arange(n_rows).reshape(self.n_sep, len(self.pairs), sides)
            col = ks[:, None, None] * nx + agents[None] * 2 * d
            sep_r = np.broadcast_to(row[..., None], col.shape + (d,)).reshape(-1)
            sep_c = (col[..., None] + np.arange(d)).reshape(-1)
            # each row's drone-step slack (a pair's row: its first drone's)
            soft = ((ks[:, None, None] - 1) * n + agents[None])[..., :sides].reshape(-1)
            a_sep = sp.hstack(
                [
                    sp.csc_matrix((np.ones(sep_r.size), (sep_r, sep_c)), shape=(n_rows, n_core)),
                    sp.csc_matrix((np.ones(n_rows), (np.arange(n_rows), soft)), shape=(n_rows, n_slack)),
                ]
            )
            rows.append(a_sep)
            lows.append(np.full(n_rows, -np.inf))
            highs.append(np.full(n_rows, np.inf))
        if self.floor is not None:
            # z of drone i at step k = 1..N, plus its slack, above the floor
            z_sel = sp.kron(sp.eye(n), sp.csc_matrix(([1.0], ([0], [d - 1])), shape=(1, 2 * d)))
            a_floor = sp.hstack(
                [sp.kron(skip0, z_sel), sp.csc_matrix((n_floor, horizon * nu)), sp.eye(n_floor, n_slack, k=n_soft)]
            )
            rows.append(a_floor)
            lows.append(np.full(n_floor, self.floor))
            highs.append(np.full(n_floor, np.inf))
        if n_obs:
            # g . p_ik + s >= gap - dist(p_bar) + g . p_bar: drone i at step k = 1..n_sep kept on
            # the free side of the obstacle's tangent plane at its predicted position p_bar
            obs_r = np.repeat(np.arange(n_obs), d)
            obs_c = (ks[:, None, None] * nx + np.arange(n)[None, :, None] * 2 * d + np.arange(d)).reshape(-1)
            a_obs = sp.hstack(
                [sp.csc_matrix((np.ones(obs_r.size), (obs_r, obs_c)), shape=(n_obs, n_core)), sp.eye(n_obs, n_slack)]
            )
            self._obs_row0 = sum(r.shape[0] for r in rows)
            rows.append(a_obs)
            lows.append(np.full(n_obs, -np.inf))
            highs.append(np.full(n_obs, np.inf))
        if n_slack:
            rows.append(sp.hstack([sp.csc_matrix((n_slack, n_core)), sp.eye(n_slack)]))
            lows.append(np.zeros(n_slack))  # s >= 0
            highs.append(np.full(n_slack, np.inf))
        a_mat = sp.vstack(rows, format="csc")
        a_mat.sort_indices()
        self.l, self.u = np.concatenate(lows), np.concatenate(highs)
        self.n_eq, self.n_box = a_eq.shape[0], a_box.shape[0]
        if self.pairs:
            self._sep_idx = self._locate(a_mat, self.n_eq + self.n_box, sep_r, sep_c)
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
            eps_abs=self.settings.eps_abs,
            eps_rel=self.settings.eps_rel,
            max_iter=self.settings.max_iter,
            polishing=False,
        )
        previous, self.prev = self.prev, None
        if previous is not None:  # the same states and inputs, new slacks at 0
            self.prev = np.concatenate([previous[:n_core], np.zeros(self.n_z - n_core)])
            self.solver.warm_start(x=self.prev)
        self._normal = None  # the separation rows' unit normals in A

    @staticmethod
    def _locate(a_mat, row0, rows, cols):
        """Indices in the CSC data array of the entries (row0 + rows, cols) (for
        ``update(Ax_idx=...)``): a canonical CSC matrix stores its entries sorted by (column, row)."""
        n_rows = a_mat.shape[0]
        stored = np.repeat(np.arange(a_mat.shape[1], dtype=np.int64), np.diff(a_mat.indptr)) * n_rows + a_mat.indices
        return np.searchsorted(stored, np.asarray(cols, dtype=np.int64) * n_rows + row0 + np.asarray(rows))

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
            unit = diff / np.maximum(dist, 1e-9)  # (n_sep, pairs, d) in the scaled metric
            # any unit normal n gives a safe pair n . W (p_i - p_j) >= d_min (|x| >= n . x): the
            # rows keep their normals, and A is refactored, only when a near pair's direction has
            # turned by more than REFRESH_COS since (a row is then at most 1/REFRESH_COS stricter)
            stale = self._normal is None or np.any(np.sum(unit * self._normal, -1)[:, near] < REFRESH_COS)
            if near.any() and stale:
                self._normal = unit
                normal = unit * self.metric
                coef = np.stack([normal, -normal], axis=-2).reshape(-1)  # row order of _sep_idx
                coefficients.append((coef, self._sep_idx))
            if self._split:
                # the pair split at its predicted midpoint m: n . W p_i >= n . W m + d_min / 2 and
                # -n . W p_j >= -n . W m + d_min / 2, which add up to the pair's row
                normal = unit if self._normal is None else self._normal
                mid = np.sum(normal * (pred[ks, self._pi] + pred[ks, self._pj]) * self.metric, -1) / 2
                half = self.separation / 2
                bounds = np.stack([np.where(near, mid + half, -np.inf), np.where(near, half - mid, -np.inf)], -1)
            else:
                bounds = np.broadcast_to(np.where(near, self.separation, -np.inf), (self.n_sep, len(self.pairs)))
            rows = slice(self.n_eq + self.n_box, self.n_eq + self.n_box + bounds.size)
            self.l[rows] = bounds.reshape(-1)
            update.update(l=self.l)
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
