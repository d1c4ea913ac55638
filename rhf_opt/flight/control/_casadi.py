"""Nonlinear MPC of a quadrotor's translational dynamics with CasADi.

Model (per drone, yaw held at zero): state ``x = [p (3), v (3)]``, input ``u = [T, phi, theta]``
(mass-normalized collective thrust, roll, pitch), acceleration
``a = [T cos(phi) sin(theta), -T sin(phi), T cos(phi) cos(theta) - g]``; thrust and tilt are
bounded, speed by ``|v|^2 <= v_max^2``. Constraints: clearance to the nearest ``K_OBSTACLES``
vertical cylinders (rows only for as many as the mission has), the tangent half-plane of every
other obstacle (maps included) at the previous prediction (``clearance``), and separation from
the other drones' predicted positions on the first ``separation_steps`` steps (parameters).
The NLP is built once (multiple shooting, SX) and solved each step warm-started from the shifted
previous solution, either converged (``ipopt``, or ``fatrop`` where available) or as a
real-time iteration (``rti``: :class:`GaussNewtonRTI`, one Gauss-Newton SQP step whose convex QP
``qrqp`` solves). The separation rows carry a slack per step, and a drone without a previous
solution starts from a dynamically consistent guess.
2D missions fly at a fixed altitude: only the horizontal accelerations are returned.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._settings import CasadiSettings

G = 9.81
K_OBSTACLES = 4
#: Active-set iterations of the real-time iteration's one QP: a bounded cost per step (the
#: shifted previous solution and multipliers warm-start it, so a few usually suffice).
RTI_QP_ITERATIONS = 50
#: Cost of the separation rows' slack (linear, quadratic; as the OSQP MPC's): two drones that
#: start closer than the separation leave a feasible problem that pushes them apart.
SLACK_LINEAR, SLACK_QUADRATIC = 1e3, 1e4


class GaussNewtonRTI:
    """One Gauss-Newton SQP step of an NLP with a quadratic cost (a real-time iteration): the
    cost's Hessian (constant) and the constraints linearized at the guess form one convex QP,
    solved by ``qrqp`` warm-started from the previous multipliers; the step is taken in full.
    The constraints' curvature is left out (Gauss-Newton), so the QP is convex from any guess.
    Called like an ``nlpsol`` (``x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0``); ``stats()`` says
    whether the QP was solved. The QP's data comes from one compiled call, bounds included, so
    no array crosses between NumPy and CasADi but the guess, the parameters and the step."""

    def __init__(self, nlp: dict, qp_iterations: int):
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        hess, jac = ca.hessian(f, w)[0], ca.jacobian(g, w)
        self.hessian = ca.Function("rti_h", [w, p], [hess])(ca.DM.zeros(w.shape), ca.DM.zeros(p.shape))
        lbx, ubx, lbg, ubg = (ca.SX.sym(k, n) for k, n in (("lbx", w.shape[0]), ("ubx", w.shape[0]),
                                                             ("lbg", g.shape[0]), ("ubg", g.shape[0])))  # fmt: skip
        self.data = ca.Function(
            "rti_data", [w, p, lbx, ubx, lbg, ubg], [ca.gradient(f, w), jac, lbg - g, ubg - g, lbx - w, ubx - w]
        )
        opts = {"max_iter": qp_iterations, "print_iter": False, "print_header": False, "error_on_fail": False}
        self.qp = ca.conic("rti_qp", "qrqp", {"h": hess.sparsity(), "a": jac.sparsity()}, opts)
        self._bounds: tuple = ()
        self._success = False

    def __call__(self, x0, p, lbx, ubx, lbg, ubg, lam_x0=None, lam_g0=None) -> dict:
        if not self._bounds or any(a is not b for a, b in zip(self._bounds[0], (lbx, ubx, lbg, ubg))):
            self._bounds = ((lbx, ubx, lbg, ubg), [ca.DM(b) for b in (lbx, ubx, lbg, ubg)])  # converted once
        grad, jac, lba, uba, dlo, dhi = self.data(x0, p, *self._bounds[1])
        warm = {} if lam_x0 is None else {"lam_x0": lam_x0, "lam_a0": lam_g0}
        sol = self.qp(h=self.hessian, g=grad, a=jac, lba=lba, uba=uba, lbx=dlo, ubx=dhi, **warm)
        # a QP stopped at its iteration cap gives its last iterate: taken (a real-time iteration
        # bounds its work per step, and the next step goes on from there)
        st = self.qp.stats()
        self._success = bool(st["success"]) or st.get("unified_return_status") == "SOLVER_RET_LIMITED"
        return {"x": x0 + sol["x"].full().ravel(), "lam_x": sol["lam_x"], "lam_g": sol["lam_a"]}

    def stats(self) -> dict:
        return {"success": self._success}


class QuadrotorMPC:
    """Nonlinear MPC of each drone's translational quadrotor dynamics (thrust, roll, pitch) with
    CasADi, one NLP per drone with the others' predicted positions as parameters; a
    :class:`~rhf_opt.flight.control.Controller`.

    Arguments:
        n, d: drones and dimension (2D missions fly at a fixed height).
        dt: the control step (s); horizon: steps predicted.
        max_speed, max_accel: the limits (m/s, m/s^2; the thrust's bound follows).
        separation: the least distance between two drones' centres, in ``metric``.
        cylinders: (C, 5) the mission's cylinders (rows for the nearest few).
        radius, margin: the body radius and the safety margin kept from the cylinders (m).
        metric: (d,) scales of the separation's coordinates (default ones).
        clearance: the other obstacles, as :class:`~rhf_opt.flight.control.LinearMPC` takes them.
        settings: mode, solver (``"ipopt"`` or ``"fatrop"``) and weights (:class:`CasadiSettings`).
    """

    def __init__(
        self,
        n: int,
        d: int,
        dt: float,
        horizon: int,
        max_speed: float,
        max_accel: float,
        *,
        separation: float = 0.3,
        cylinders: np.ndarray | None = None,
        radius: float = 0.12,
        margin: float = 0.1,
        metric=None,
        clearance=None,
        settings: CasadiSettings | None = None,
    ):
        settings = CasadiSettings() if settings is None else settings
        mode, separation_steps, tilt_max = settings.mode, settings.separation_steps, settings.tilt_max
        q_pos, q_vel, r_u = settings.q_pos, settings.q_vel, settings.r_u
        self.n, self.d, self.dt, self.N, self.mode = n, d, dt, horizon, mode
        self.name = "casadi" if mode == "converged" else "casadi_rti"
        self.cylinders = np.zeros((0, 5)) if cylinders is None else np.asarray(cylinders)
        self.radius = radius
        self.clearance = clearance  # (distance - required gap, gradient) at points (m, d), or None
        N = horizon
        # separation in the mission's metric (the vertical over the downwash; 1 in 2D)
        scale = ca.DM(np.asarray(metric, dtype=float) if metric is not None and d == 3 else np.ones(3))
        X, U = ca.SX.sym("X", 6, N + 1), ca.SX.sym("U", 3, N)
        S = ca.SX.sym("S", N)  # per step, the slack of the separation rows (as the OSQP MPC's)
        x0, ref = ca.SX.sym("x0", 6), ca.SX.sym("ref", 6, N + 1)
        others = ca.SX.sym("others", 3 * max(n - 1, 1), N + 1)
        # rows only for what exists: up to K_OBSTACLES nearest cylinders, separation on the first
        # separation_steps steps (as the OSQP MPC's: they matter for the next moves)
        self.k_cyl = min(K_OBSTACLES, len(self.cylinders))
        n_sep = min(N, separation_steps)
        obst = ca.SX.sym("obst", 3, self.k_cyl)
        plane = ca.SX.sym("plane", 4, N)  # per step: normal (3), offset of g . p >= c
        t_max = min(2.0 * G, np.hypot(G, max_accel) * 1.2)
        hover = ca.DM([G, 0.0, 0.0])
        cost, g, lbg, ubg = 0, [X[:, 0] - x0], [0.0] * 6, [0.0] * 6
        for k in range(N):
            t, phi, th = U[0, k], U[1, k], U[2, k]
            acc = ca.vertcat(t * ca.cos(phi) * ca.sin(th), -t * ca.sin(phi), t * ca.cos(phi) * ca.cos(th) - G)
            p, v = X[:3, k], X[3:, k]
            nxt = ca.vertcat(p + dt * v + 0.5 * dt**2 * acc, v + dt * acc)
            g.append(X[:, k + 1] - nxt)
            lbg += [0.0] * 6
            ubg += [0.0] * 6
            e = X[:, k + 1] - ref[:, k + 1]
            cost += q_pos * ca.sumsqr(e[:3]) + q_vel * ca.sumsqr(e[3:]) + r_u * ca.sumsqr(U[:, k] - hover)
            cost += SLACK_LINEAR * S[k] + SLACK_QUADRATIC * S[k] ** 2
            pk = X[:3, k + 1]
            g.append(ca.sumsqr(X[3:, k + 1]))
            lbg.append(-ca.inf)
            ubg.append(max_speed**2)
            for j in range(n - 1 if k < n_sep else 0):
                g.append(ca.sumsqr(scale * (pk - others[3 * j : 3 * j + 3, k + 1])) + S[k])
                lbg.append(separation**2)
                ubg.append(ca.inf)
            for j in range(self.k_cyl):
                g.append(ca.sumsqr(pk[:2] - obst[:2, j]) - (obst[2, j] + radius + margin) ** 2)
                lbg.append(0.0)
                ubg.append(ca.inf)
            if clearance is not None:
                g.append(ca.dot(plane[:3, k], pk) + S[k] - plane[3, k])
                lbg.append(0.0)
                ubg.append(ca.inf)
        w = ca.vertcat(ca.vec(X), ca.vec(U), S)
        params = ca.vertcat(x0, ca.vec(ref), ca.vec(others), ca.vec(obst), ca.vec(plane))
        nlp = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": params}
        if mode == "rti":
            self.solver = GaussNewtonRTI(nlp, RTI_QP_ITERATIONS)
        elif settings.solver == "fatrop":
            self.solver = ca.nlpsol(
                "mpc",
                "fatrop",
                nlp,
                {
                    "structure_detection": "auto",
                    "print_time": False,
                    "fatrop": {"print_level": 0},
                    "error_on_fail": False,
                },
            )
        else:
            self.solver = ca.nlpsol(
                "mpc",
                "ipopt",
                nlp,
                {
                    "print_time": False,
                    "error_on_fail": False,
                    "ipopt": {
                        "print_level": 0,
                        "sb": "yes",
                        "max_iter": 100,
                        # a warm start near the solution: a small first barrier parameter and
                        # small pushes off the bounds, or ipopt first walks away from it (paper_sim3d:
                        # 4.4 -> 2.9-3.8 ms per drone per step, forest 6.7 -> 4.2, the same tracking)
                        "warm_start_init_point": "yes",
                        "mu_init": 1e-4,
                        "warm_start_bound_push": 1e-6,
                        "warm_start_mult_bound_push": 1e-6,
                        "warm_start_slack_bound_push": 1e-6,
                        "tol": 1e-6,
                    },
                },
            )
        nw = w.shape[0]
        lbx, ubx = -np.inf * np.ones(nw), np.inf * np.ones(nw)
        off = 6 * (N + 1)
        lbx[off : off + 3 * N : 3], ubx[off : off + 3 * N : 3] = 0.2 * G, t_max
        for c in (1, 2):
            lbx[off + c : off + 3 * N : 3], ubx[off + c : off + 3 * N : 3] = -tilt_max, tilt_max
        lbx[off + 3 * N :] = 0.0  # slacks
        self.lbx, self.ubx, self.lbg, self.ubg = lbx, ubx, np.array(lbg), np.array(ubg)
        self.off, self.nw = off, nw
        self.guess = [None] * n
        self.lam = [None] * n

    def _lift(self, x):
        """2D (n, 2) arrays to 3D at altitude 0 (the plant keeps its altitude)."""
        return x if self.d == 3 else np.concatenate([x, np.zeros(x.shape[:-1] + (1,))], -1)

    def __call__(self, p, v, p_ref, v_ref, a_ref):
        n, N = self.n, self.N
        p3, v3, pr3, vr3 = (self._lift(x) for x in (p, v, p_ref, v_ref))
        acc = np.zeros((n, 3))
        ok_all = True
        # other drones' predictions: their previous solutions, else where they are now carried
        # along their references' motion (their references alone may be a metre away)
        preds = []
        for i in range(n):
            if self.guess[i] is not None:
                preds.append(self.guess[i][: 6 * (N + 1)].reshape(N + 1, 6)[:, :3])
            else:
                preds.append(p3[i] + (pr3[:, i] - pr3[:1, i]))
        planes = self._planes(np.stack(preds))  # (n, N, 4)
        for i in range(n):
            x0 = np.concatenate([p3[i], v3[i]])
            ref = np.concatenate([pr3[:, i], vr3[:, i]], -1)
            oth = np.concatenate([preds[j] for j in range(n) if j != i], -1) if n > 1 else np.zeros((N + 1, 3))
            obst = self._nearest(p3[i])  # (3, K)
            # casadi's vec() is column-major: per time step (per obstacle) the entries in a row
            par = np.concatenate([x0, ref.reshape(-1), oth.reshape(-1), obst.T.reshape(-1), planes[i].reshape(-1)])
            guess = self._initial_guess(i, x0, ref)
            kw = dict(x0=guess, p=par, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
            if self.lam[i] is not None:
                kw.update(lam_x0=self.lam[i][0], lam_g0=self.lam[i][1])
            sol = self.solver(**kw)
            ok = self.solver.stats()["success"]
            wsol = sol["x"] if isinstance(sol["x"], np.ndarray) else sol["x"].full().ravel()
            if ok and np.all(np.isfinite(wsol)):
                self.guess[i] = wsol
                self.lam[i] = (sol["lam_x"], sol["lam_g"])  # kept as CasADi's: passed back as they are
                u = wsol[self.off : self.off + 3]
            else:
                ok_all = False
                u = self._fallback(i)
            t, phi, th = u
            acc[i] = [t * np.cos(phi) * np.sin(th), -t * np.sin(phi), t * np.cos(phi) * np.cos(th) - G]
        return acc[:, : self.d], ok_all

    def _initial_guess(self, i, x0, ref):
        N = self.N
        if self.guess[i] is None:
            # dynamically consistent: hovering thrust, the drone coasting at its velocity (the
            # references with the measured start would break the dynamics at the first step,
            # which one real-time iteration does not repair)
            k = np.arange(N + 1)[:, None] * self.dt
            xs = np.concatenate([x0[:3] + k * x0[3:], np.broadcast_to(x0[3:], (N + 1, 3))], -1)
            us = np.tile([G, 0.0, 0.0], N)
            return np.concatenate([xs.reshape(-1), us, np.zeros(N)])
        w = self.guess[i]
        xs = w[: 6 * (N + 1)].reshape(N + 1, 6)
        us = w[self.off : self.off + 3 * N].reshape(N, 3)
        slack = w[self.off + 3 * N :]
        xs = np.vstack([xs[1:], xs[-1:]])
        xs[0] = x0
        us = np.vstack([us[1:], us[-1:]])
        return np.concatenate([xs.reshape(-1), us.reshape(-1), np.concatenate([slack[1:], slack[-1:]])])

    def _fallback(self, i):
        """Shifted previous solution's next input, else hover."""
        if self.guess[i] is not None:
            u = self.guess[i][self.off + 3 : self.off + 6]
            self.guess[i], self.lam[i] = None, None
            return u
        return np.array([G, 0.0, 0.0])

    def _planes(self, preds):
        """The half-planes g . p >= g . p_bar - gap(p_bar) at the drones' predicted positions
        p_bar (n, N+1, 3) of steps 1..N, as (n, N, 4); rows that cannot bind (0 >= -1) without
        obstacles. One call of the distance field for all drones."""
        out = np.tile([0.0, 0.0, 0.0, -1.0], (self.n, self.N, 1))
        if self.clearance is None:
            return out
        at = preds[:, 1:, : self.d]
        gap, grad = self.clearance(at.reshape(-1, self.d))
        grad = grad.reshape(at.shape)
        out[..., : self.d] = grad
        out[..., 3] = np.einsum("nkd,nkd->nk", grad, at) - gap.reshape(at.shape[:2])
        return out

    def _nearest(self, p):
        """The ``k_cyl`` nearest cylinders' (x, y, radius) as (3, k_cyl)."""
        cyl = self.cylinders
        dist = np.hypot(cyl[:, 0] - p[0], cyl[:, 1] - p[1]) - cyl[:, 2]
        return cyl[np.argsort(dist)[: self.k_cyl], :3].T
