"""The plant stepped by MuJoCo: the same digital loop as :mod:`armopt.simulate`.

The controller is armopt's own (the CasADi function of
:func:`armopt.simulate.controller_function`), evaluated once per tick on the
measured state; its motor torques go to the MJCF model's motors
(:mod:`armopt.mjcf`) and are held over the tick, as is an end-effector force
pulse, applied at the tip as MuJoCo joint forces (``mj_applyFT``, MuJoCo's own
Jacobian at the tick). Between ticks MuJoCo integrates the plant with RK4 at a
step of at most :data:`armopt.mjcf.TIMESTEP` (docs/model.md, "MuJoCo").

``mujoco`` is an optional extra (``pip install 'armopt[mujoco]'``); this module
imports it only when a run asks for it.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import mjcf
from .errors import ArmoptError

INSTALL_HINT = "pip install 'armopt[mujoco]'"


class EngineUnavailable(ArmoptError):
    """The MuJoCo engine was asked for but ``mujoco`` is not installed."""


def available() -> bool:
    """Whether ``mujoco`` can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def require():
    """The ``mujoco`` module, or :class:`EngineUnavailable` with the install hint."""
    try:
        import mujoco
    except ImportError:
        raise EngineUnavailable(f"the mujoco engine needs the mujoco package: {INSTALL_HINT}") from None
    return mujoco


def substeps_for(dt: float, timestep: float = mjcf.TIMESTEP) -> int:
    """MuJoCo steps per control tick of ``dt`` [s], so that each is at most ``timestep``."""
    return max(1, math.ceil(dt / timestep * (1 - 1e-12)))


@functools.lru_cache(maxsize=16)
def _compiled(xml: str):
    return require().MjModel.from_xml_string(xml)


class _Controller:
    """``torque_function`` evaluated through CasADi's buffer interface: the
    arguments are numpy arrays it reads in place, so a tick costs about a
    microsecond instead of the ~100 us of a Python-level call."""

    def __init__(self, torque_function, p_model, tau_max):
        self.x, self.ref, self.noise = np.zeros(4), np.zeros(torque_function.size1_in(1)), np.zeros(4)
        self.p, self.tau_max = np.array(p_model, dtype=float), np.array(tau_max, dtype=float)
        self.tau = np.zeros(2)
        self._function = torque_function
        self._trigger = None
        if hasattr(torque_function, "buffer"):
            self._buffer, self._trigger = torque_function.buffer()
            for i, array in enumerate((self.x, self.ref, self.noise, self.p, self.tau_max)):
                self._buffer.set_arg(i, memoryview(array))
            self._buffer.set_res(0, memoryview(self.tau))

    def __call__(self, x, ref, noise) -> np.ndarray:
        self.x[:], self.ref[:], self.noise[:] = x, ref, noise
        if self._trigger is not None:
            self._trigger()
        else:
            self.tau[:] = np.asarray(self._function(self.x, self.ref, self.noise, self.p, self.tau_max)).reshape(2)
        return self.tau


class Plant:
    """An arm as a MuJoCo model and its data, read and written in armopt's
    absolute coordinates: state ``x`` shape (4,), order [q1, q2, qd1, qd2]."""

    def __init__(self, arm, obstacles=(), timestep: float = mjcf.TIMESTEP):
        mujoco = require()
        self._mujoco = mujoco
        self.arm = arm
        skip = not mjcf.can_collide(arm, obstacles)
        self.model = _compiled(mjcf.to_xml(arm, obstacles, timestep=timestep, skip_contacts=skip))
        self.data = mujoco.MjData(self.model)
        self._link2 = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "link2")
        self._tip = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "tip")
        self._force = np.zeros(3)
        self._zero = np.zeros(3)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def set_state(self, x):
        qpos, qvel = mjcf.to_mujoco(x[:2], x[2:])
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.qfrc_applied[:] = 0.0
        self._mujoco.mj_forward(self.model, self.data)

    def state(self) -> np.ndarray:
        q, qd = mjcf.from_mujoco(self.data.qpos, self.data.qvel)
        return np.concatenate([q, qd])

    def tip_force(self, force):
        """Hold an end-effector force (Fx, Fy) [N] at the tip until the next call."""
        self.data.qfrc_applied[:] = 0.0
        if force[0] == 0.0 and force[1] == 0.0:
            return
        mujoco = self._mujoco
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        self._force[:2] = force
        point = self.data.site_xpos[self._tip].copy()
        mujoco.mj_applyFT(self.model, self.data, self._force, self._zero, point, self._link2, self.data.qfrc_applied)

    def step(self, tau, steps: int = 1):
        """``steps`` MuJoCo steps with motor torques ``tau`` [N m] (the arm's actuation) held."""
        self.data.ctrl[:] = tau
        self._mujoco.mj_step(self.model, self.data, nstep=steps)

    def in_contact(self) -> bool:
        return self.data.ncon > 0


def simulate(torque_function, p_model, plant_arm, x0, reference, dt, tau_max, forces, noise, obstacles=(), timestep=mjcf.TIMESTEP):
    """The closed loop of :func:`armopt.simulate.simulate` with MuJoCo as the plant.

    ``torque_function(x, ref, noise, p_model, tau_max) -> tau``: the saturated
    controller of one tick. Returns ``(states (n + 1, 4), torques (n, 2),
    contact_ticks)``; ``contact_ticks`` counts the ticks that ended with the arm
    touching an obstacle (MuJoCo resolves the contact; the builtin plant has none).
    MuJoCo steps ``dt`` in equal steps of at most ``timestep`` [s].
    """
    substeps = substeps_for(dt, timestep)
    plant = Plant(plant_arm, obstacles, timestep=dt / substeps)
    plant.set_state(np.asarray(x0, dtype=float))
    n = len(reference)
    states = np.empty((n + 1, 4))
    torques = np.empty((n, 2))
    states[0] = x0
    contact_ticks = 0
    controller = _Controller(torque_function, p_model, tau_max)
    for k in range(n):
        tau = controller(states[k], reference[k], noise[k])
        plant.tip_force(forces[k])
        plant.step(tau, substeps)
        torques[k] = tau
        states[k + 1] = plant.state()
        contact_ticks += plant.in_contact()
    return states, torques, contact_ticks
