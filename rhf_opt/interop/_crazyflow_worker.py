"""Fly references through crazyflow's Crazyflie state controller (run as a script in its own process).

Usage: ``python _crazyflow_worker.py IN.npz OUT.npz``. It imports nothing of rhf_opt: crazyflow
sets ``SCIPY_ARRAY_API=1`` and refuses to import after SciPy, and it may live in another
environment than rhf-opt (it pins its own JAX). ``IN.npz`` holds:

- ``ref`` (K, n, 16): state commands ``[x y z vx vy vz ax ay az qx qy qz qw wx wy wz]`` per control tick;
- ``start`` (W, n, 3): each world's initial positions;
- ``gust`` (K, W, n, 3): disturbance accelerations (m/s^2) per tick;
- ``drone`` (str), ``control_hz``, ``physics_hz``, ``hover_ticks`` (ticks of hover at the start
  before the references begin).

``OUT.npz`` gets ``pos``, ``vel`` (K, W, n, 3) after each tick and ``version``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

import crazyflow  # first: it must set SCIPY_ARRAY_API before anything imports SciPy
import crazyflow.sim.functional as F
import jax
import jax.numpy as jnp
import numpy as np
from crazyflow.sim import Sim


def fly(ref, start, gust, drone, control_hz, physics_hz, hover_ticks):
    k, n = ref.shape[:2]
    worlds = start.shape[0]
    sim = Sim(n_worlds=worlds, n_drones=n, drone=drone, control="state", freq=physics_hz, state_freq=control_hz)
    mass = jnp.asarray(sim.data.params.mass).reshape(())
    data = sim.data.replace(states=sim.data.states.replace(pos=jnp.asarray(start, jnp.float32)))
    hover = np.zeros((hover_ticks, worlds, n, 16), np.float32)
    hover[..., :3] = start
    hover[..., 12] = 1.0
    cmds = jnp.concatenate(
        [jnp.asarray(hover), jnp.broadcast_to(jnp.asarray(ref, jnp.float32)[:, None], (k, worlds, n, 16))]
    )
    forces = jnp.concatenate([jnp.zeros((hover_ticks, worlds, n, 3), jnp.float32), jnp.asarray(gust, jnp.float32)])
    step, substeps = sim._step, physics_hz // control_hz

    def tick(data, x):
        cmd, force = x
        data = F.state_control(data, cmd)
        data = data.replace(states=data.states.replace(force=mass * force))
        data = step(data, n_steps=substeps)
        return data, (data.states.pos, data.states.vel)

    _, (pos, vel) = jax.jit(lambda d, xs: jax.lax.scan(tick, d, xs))(data, (cmds, forces))
    return np.asarray(pos)[hover_ticks:], np.asarray(vel)[hover_ticks:]


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (prctl PR_SET_PDEATHSIG): the parent
    runs it in a session of its own, so a signal to the parent's group does not reach it."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before the call
            sys.exit(1)


def main(argv):
    _die_with_parent()
    src, dst = argv
    with np.load(src) as f:
        args = {key: f[key] for key in f.files}
    pos, vel = fly(
        args["ref"],
        args["start"],
        args["gust"],
        str(args["drone"]),
        int(args["control_hz"]),
        int(args["physics_hz"]),
        int(args["hover_ticks"]),
    )
    np.savez(dst, pos=pos, vel=vel, version=crazyflow.__version__)


if __name__ == "__main__":
    main(sys.argv[1:])
