"""Closed-loop simulation of a digital controller on the arm.

The controller runs at ``rate_hz``; its motor torques are held between ticks
(zero-order hold) and saturated at the torque limits. Between ticks the plant,
which may differ from the planned arm, is integrated by RK4 with several
substeps, from the same derived dynamics. An end-effector force pulse enters as
``J(q)^T F``, with ``J`` taken at each tick. The whole run is one CasADi
``mapaccum`` call.

``engine="mujoco"`` runs the same loop (the same controller function, the same
hold, saturation, force and noise) with MuJoCo stepping the plant instead
(:mod:`armopt.mujoco_engine`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import dynamics
from .controllers import REFERENCE_SIZE
from .integrate import rk4_step


ENGINES = ("builtin", "mujoco")


@functools.lru_cache(maxsize=32)
def controller_function(controller, actuation: str) -> ca.Function:
    """``(x, ref, noise, p_model, tau_max) -> tau``: one tick's saturated motor torques
    [N m] from the state ``x`` measured with ``noise`` added (both engines use it)."""
    x = ca.SX.sym("x", 4)
    ref = ca.SX.sym("ref", REFERENCE_SIZE)
    noise = ca.SX.sym("noise", 4)
    p_model = ca.SX.sym("p_model", len(dynamics.PARAMETER_NAMES))
    tau_max = ca.SX.sym("tau_max", 2)
    S_inv = ca.DM(np.linalg.inv(dynamics.actuation_matrix(actuation)))
    tau = controller.torques(x + noise, ref, p_model, S_inv)
    tau = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
    return ca.Function("controller", [x, ref, noise, p_model, tau_max], [tau], {"cse": True})


@functools.lru_cache(maxsize=32)
def tick_function(controller, actuation: str, substeps: int) -> ca.Function:
    """``(x, ref, noise, force, p_model, p_plant, tau_max, dt) -> (x_next, tau)``."""
    x = ca.SX.sym("x", 4)
    ref = ca.SX.sym("ref", REFERENCE_SIZE)
    noise = ca.SX.sym("noise", 4)
    force = ca.SX.sym("force", 2)
    p_model = ca.SX.sym("p_model", len(dynamics.PARAMETER_NAMES))
    p_plant = ca.SX.sym("p_plant", len(dynamics.PARAMETER_NAMES))
    tau_max = ca.SX.sym("tau_max", 2)
    dt = ca.SX.sym("dt")
    tau = controller_function(controller, actuation)(x, ref, noise, p_model, tau_max)
    extra = ca.mtimes(dynamics.jacobian(x[:2], p_plant).T, force)
    step = rk4_step(actuation, substeps)
    x_next = step(x, tau, tau, tau, extra, dt, p_plant)
    return ca.Function("tick", [x, ref, noise, force, p_model, p_plant, tau_max, dt], [x_next, tau])


@functools.lru_cache(maxsize=32)
def _loop(controller, actuation: str, substeps: int, ticks: int) -> ca.Function:
    return tick_function(controller, actuation, substeps).mapaccum("loop", ticks, [0], [0])


@dataclass
class Run:
    """A simulated run: times ``t`` (n + 1,), states ``x`` (n + 1, 4), the
    applied motor torques ``tau`` (n, 2), held over ``[t_k, t_k+1)``; the
    ``engine`` that stepped the plant, and (MuJoCo only) how many ticks ended
    with the arm touching an obstacle."""

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    engine: str = "builtin"
    contact_ticks: int = 0


def simulate(
    controller, model_arm, plant_arm, x0, reference, dt, tau_max=None, forces=None, noise=None, substeps=4,
    engine="builtin", obstacles=(),
) -> Run:
    """Run ``controller`` for ``len(reference)`` ticks of ``dt`` [s].

    ``reference``: (n, 12) per tick (see :mod:`armopt.controllers`);
    ``forces``: (n, 2) end-effector force [N] held over each tick; ``noise``:
    (n, 4) added to the measured state; ``tau_max``: (2,) motor torque limits.
    ``engine``: ``"builtin"`` (RK4 with ``substeps`` per tick) or ``"mujoco"``
    (MuJoCo's RK4 at a step of at most :data:`armopt.mjcf.TIMESTEP`, with
    ``obstacles`` as geoms the arm can touch).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if plant_arm.actuation != model_arm.actuation:
        raise ValueError("the plant and the model must share their actuation")
    n = len(reference)
    forces = np.zeros((n, 2)) if forces is None else np.asarray(forces, dtype=float)
    noise = np.zeros((n, 4)) if noise is None else np.asarray(noise, dtype=float)
    limit = np.full(2, np.inf) if tau_max is None else np.asarray(tau_max, dtype=float)
    if engine == "mujoco":
        from . import mujoco_engine

        reference = np.asarray(reference, dtype=float)
        states, torques, contact_ticks = mujoco_engine.simulate(
            controller_function(controller, model_arm.actuation), model_arm.parameters, plant_arm,
            np.asarray(x0, dtype=float), reference, dt, limit, forces, noise, obstacles,
        )
        return Run(t=np.arange(n + 1) * dt, x=states, tau=torques, engine="mujoco", contact_ticks=contact_ticks)
    loop = _loop(controller, model_arm.actuation, substeps, n)
    states, torques = loop(
        np.asarray(x0, dtype=float), np.asarray(reference).T, noise.T, forces.T, model_arm.parameters, plant_arm.parameters, limit, dt
    )
    states = np.vstack([np.asarray(x0, dtype=float), np.asarray(states).T])
    return Run(t=np.arange(n + 1) * dt, x=states, tau=np.asarray(torques).T)
