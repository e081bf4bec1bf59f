"""Fixed-step RK4 integration of the arm, built in CasADi and run in one call.

Used by the plan audit (open-loop replay of a plan's torques) and by the
closed-loop simulator. Within a step the motor torques are given at the step's
start, middle and end (a zero-order hold gives the same value three times), so
a torque profile that is smooth within the step keeps RK4's fourth order.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import compiled, dynamics
from .buffers import Buffered


@functools.lru_cache(maxsize=8)
def rk4_step(actuation: str, substeps: int = 1) -> ca.Function:
    """``x_next = step(x, tau0, tau_half, tau1, u_extra, dt, p)``.

    ``x``: shape (4,) [rad, rad/s]; ``tau*``: motor torques [N m] at the start,
    middle and end of the step; ``u_extra``: generalized forces held over the
    step (a disturbance's ``J^T F``) [N m]; ``dt`` [s]; ``p``: arm parameters.
    ``substeps`` RK4 steps are taken inside, with torques interpolated
    quadratically through the three given values.
    """
    x = ca.SX.sym("x", 4)
    t0, tm, t1 = ca.SX.sym("tau0", 2), ca.SX.sym("tau_half", 2), ca.SX.sym("tau1", 2)
    extra = ca.SX.sym("u_extra", 2)
    dt = ca.SX.sym("dt")
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    S = ca.DM(dynamics.actuation_matrix(actuation))

    def torque(s):  # quadratic through (0, t0), (1/2, tm), (1, t1)
        return t0 * (1 - s) * (1 - 2 * s) + tm * 4 * s * (1 - s) + t1 * s * (2 * s - 1)

    def f(xx, s):
        return dynamics.ode(xx, ca.mtimes(S, torque(s)) + extra, p)

    h = dt / substeps
    xk = x
    for i in range(substeps):
        s0, s1 = i / substeps, (i + 1) / substeps
        sm = (s0 + s1) / 2
        k1 = f(xk, s0)
        k2 = f(xk + h / 2 * k1, sm)
        k3 = f(xk + h / 2 * k2, sm)
        k4 = f(xk + h * k3, s1)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_step", [x, t0, tm, t1, extra, dt, p], [xk], {"cse": True})


@functools.lru_cache(maxsize=16)
def _rollout(actuation: str, steps: int, substeps: int, compile: bool = False) -> Buffered:
    step = rk4_step(actuation, substeps)
    if compile:  # the step compiled to C and kept (armopt.compiled): the same numbers, bit for bit
        step = compiled.one(step)
    return Buffered(step.mapaccum("rollout", steps, [0], [0]))


def integrate_torques(arm, x0, times, torque_of_t, substeps: int = 1, compile: bool = False) -> np.ndarray:
    """States at ``times`` (shape (n, 4)) from ``x0`` under motor torques ``torque_of_t``.

    ``torque_of_t(t)`` takes an array of times and returns shape (len(t), 2).
    ``compile``: the RK4 step compiled (:mod:`armopt.compiled`, where it can be).
    """
    times = np.asarray(times, dtype=float)
    steps = len(times) - 1
    dt = np.diff(times)
    if not np.allclose(dt, dt[0], rtol=1e-9, atol=0):
        raise ValueError("integrate_torques needs uniformly spaced times")
    middle = times[:-1] + dt / 2
    # One call on the steps' ends and middles, interleaved: t_0, t_1/2, t_1, ...
    both = np.empty(2 * steps + 1)
    both[0::2], both[1::2] = times, middle
    tau = np.asarray(torque_of_t(both), dtype=float).T
    tau0, tau_mid, tau1 = tau[:, 0:-1:2], tau[:, 1::2], tau[:, 2::2]
    rollout = _rollout(arm.actuation, steps, substeps, bool(compile and compiled.available()))
    states = rollout(np.asarray(x0, dtype=float), tau0, tau_mid, tau1, np.zeros((2, steps)), dt[0], arm.parameters)[0]
    return np.vstack([np.asarray(x0, dtype=float), states.T])
