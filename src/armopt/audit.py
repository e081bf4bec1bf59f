"""The audit: what a plan does between the nodes, checked densely, with units,
thresholds and a verdict (docs/accuracy.md).

- **Local error** [rad], the accuracy criterion: on each interval, the plan's own
  torques are integrated from the interval's start state by RK4 at a step far
  below the mesh's (checked against SciPy's DOP853 at tight tolerances in the
  tests), and compared with the collocation polynomial over the interval. Per
  interval it is the larger of the worst angle error [rad] and
  the worst rate error [rad/s] times the interval's length [s] (the angle
  error that rate error makes over one interval). The plan meets its
  tolerance when every interval's local error is at most
  ``transcription.tolerance``.
- **Replay error** [rad]: the plan's torques replayed open loop from the start
  over the whole plan. An open-loop unstable swing amplifies any local error
  (a pendulum passing upright), so it is reported, not judged.
- **Violations**, per kind and in its unit (torque [N m], velocity [rad/s],
  elbow [rad], angles [rad], torque rate [N m/s], obstacle [m]): the worst excess over the limit on dense samples
  between the nodes, 0 when the limit holds (slack is not a violation). One
  above its threshold (:func:`thresholds`) makes the plan ``violates-limits``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import compiled, dynamics, geometry
from .buffers import Buffered
from .integrate import integrate_torques
from .problem import Problem
from .trajectory import Trajectory

#: DOP853's tolerances for the local error: far below any sensible ``transcription.tolerance``.
RTOL, ATOL = 1e-11, 1e-13
UNITS = {"torque": "N m", "velocity": "rad/s", "elbow": "rad", "angles": "rad", "torque_rate": "N m/s", "obstacle": "m"}


class Deferred:
    """A value computed on first access: ``fn(*args)`` with ``fn`` a module-level
    function (so an audit still pickles). The diagnostics that decide no verdict
    (``max_defect``, the open-loop replay) are deferred: a repeated solve that
    never reads them does not pay for them (1.5 ms of a 12 ms solve at N = 50)."""

    __slots__ = ("fn", "args", "value")

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def __call__(self):
        # Memoised: two fields may share one deferred computation (the replay).
        if not hasattr(self, "value"):
            self.value = self.fn(*self.args)
        return self.value


@dataclass
class Audit:
    """What the plan does between the nodes (see the module's docstring for units).

    ``local_errors``: shape (N,), each interval's local error [rad];
    ``local_error``: their largest; ``tolerance`` [rad]: what they are judged
    against; ``max_defect``: largest ``|xdot_interp - f(x, tau)|`` over the samples
    [rad/s for the angle rows, rad/s^2 for the rate rows], a diagnostic;
    ``violations``: the worst excess of each limit, in its unit (0: satisfied);
    ``replay_error``: largest angle error at the goal [rad] when the plan's
    torques are replayed open loop from the start; ``replay_velocity_error``
    likewise [rad/s]; ``verdict``: ``ok``, ``inaccurate`` or ``violates-limits``;
    ``warnings``: the verdict in words, one line per finding. ``contact``: with
    obstacles, the smallest signed clearance [m] between the bodies (link
    capsules, or the tip) and the obstacles along the interpolant, and where
    (body, obstacle, time); ``violations["obstacle"]`` is minus that clearance
    where it is negative.
    """

    max_defect: float
    violations: dict
    replay_error: float
    replay_velocity_error: float
    samples_per_interval: int
    local_errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tolerance: float = float("inf")
    thresholds: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    contact: geometry.Contact | None = None

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if type(value) is Deferred:
            value = value()
            object.__setattr__(self, name, value)
        return value

    @property
    def clearance(self) -> float:
        """The smallest clearance [m] from the obstacles (+inf without any)."""
        return self.contact.clearance if self.contact is not None else float("inf")

    @property
    def local_error(self) -> float:
        return float(self.local_errors.max()) if len(self.local_errors) else 0.0

    @property
    def max_violation(self) -> float:
        return max(self.violations.values(), default=0.0)

    @property
    def accurate(self) -> bool:
        return self.local_error <= self.tolerance

    @property
    def violated(self) -> dict:
        """The limits violated beyond their thresholds: kind -> excess."""
        return {k: v for k, v in self.violations.items() if v > self.thresholds.get(k, 0.0)}

    @property
    def verdict(self) -> str:
        if self.violated:
            return "violates-limits"
        return "ok" if self.accurate else "inaccurate"


def thresholds(problem: Problem) -> dict:
    """The excess over each limit that counts as a violation, in the limit's unit.

    Torque, velocity, joint-range and torque-rate limits are enforced densely
    (Bernstein bounds), so only the solver's own tolerance is allowed: 1e-6 of
    the limit (of the largest bound, at least 1 rad, for the joint ranges). The
    elbow is enforced at the collocation points; an excess below the
    accuracy tolerance [rad] is within what the plan claims to know about its
    path. For obstacles, that tolerance moves the tip by at most the arm's reach
    times it [m].
    """
    tol = problem.transcription.tolerance
    limits = problem.limits
    out = {}
    if limits.torque is not None:
        out["torque"] = 1e-6 * max(limits.torque)
    if limits.velocity is not None:
        out["velocity"] = 1e-6 * max(limits.velocity)
    if limits.elbow is not None:
        out["elbow"] = tol
    if limits.angles is not None:
        out["angles"] = 1e-6 * max(1.0, float(np.abs(limits.angles).max()))
    if limits.torque_rate is not None:
        out["torque_rate"] = 1e-6 * max(limits.torque_rate)
    if problem.obstacles:
        out["obstacle"] = tol * sum(problem.arm.lengths)
    return out


def torque_rates(trajectory: Trajectory, samples_per_interval: int = 10) -> np.ndarray:
    """The torque polynomials' rates ``d tau / dt`` [N m/s] at ``samples_per_interval + 1``
    evenly spaced points of every interval, both ends included (each interval's
    own polynomial at its end, where a sampled time would take the next one's):
    shape (N (samples + 1), 2)."""
    torque = trajectory.torque_poly
    h = np.diff(torque.breaks)
    degree = torque.coeffs.shape[1] - 1
    if degree == 0:
        return np.zeros((len(h) * (samples_per_interval + 1), torque.coeffs.shape[2]))
    slope = torque.coeffs[:, 1:] * np.arange(1, degree + 1)[None, :, None] / h[:, None, None]
    values = [_piece_values(slope, s) for s in np.linspace(0.0, 1.0, samples_per_interval + 1)]
    return np.concatenate(values, axis=0)


def _piece_values(coeffs: np.ndarray, s: float) -> np.ndarray:
    """Every interval's own polynomial at normalised time ``s``: shape (N, dim).
    (At ``s = 1`` this is interval k's end, not interval k + 1's start.)"""
    out = coeffs[:, -1]
    for i in range(coeffs.shape[1] - 2, -1, -1):
        out = out * s + coeffs[:, i]
    return out


#: RK4 steps between two compared points of an interval in :func:`local_errors`
#: (32 per interval): against DOP853 at RTOL/ATOL the integration differs by
#: under 1e-9 rad on the bundled problems, far below any tolerance it checks.
RK4_STEPS = 4


@functools.lru_cache(maxsize=32)
def _interval_integrator(actuation: str, torque_degree: int, samples: int, steps: int) -> ca.Function:
    """One interval in normalised time ``s`` in [0, 1]: ``dx/ds = h f(x, S tau(s))``
    with ``tau(s) = sum_i c_i s^i``, by RK4; the states at ``samples + 1``
    evenly spaced ``s``. (x (4), c (2 (degree + 1)), h, p) -> (4, samples + 1)."""
    x0 = ca.SX.sym("x", 4)
    c = ca.SX.sym("c", 2 * (torque_degree + 1))
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    dt = 1.0 / (samples * steps)
    step = _rk4_step(actuation, torque_degree, dt)
    # The steps as calls of one step function (inlined): 9 ms to build against
    # 100 ms for the same expression written out, the same evaluation.
    x, out = x0, [x0]
    for k in range(samples * steps):
        x = step(x, k * dt, c, h, p)
        if (k + 1) % steps == 0:
            out.append(x)
    return ca.Function("interval_rk4", [x0, c, h, p], [ca.horzcat(*out)])


def _rk4_step(actuation: str, torque_degree: int, dt: float) -> ca.Function:
    """One RK4 step of ``dx/ds = h f(x, S tau(s))`` from ``s``: (x, s, c, h, p) -> x."""
    x = ca.SX.sym("x", 4)
    s = ca.SX.sym("s")
    c = ca.SX.sym("c", 2 * (torque_degree + 1))
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    S = ca.DM(dynamics.actuation_matrix(actuation))

    def f(x, s):
        tau = sum(c[2 * i : 2 * i + 2] * s**i for i in range(torque_degree + 1))
        return h * dynamics.ode(x, ca.mtimes(S, tau), p)

    k1 = f(x, s)
    k2 = f(x + dt / 2 * k1, s + dt / 2)
    k3 = f(x + dt / 2 * k2, s + dt / 2)
    k4 = f(x + dt * k3, s + dt)
    return ca.Function("interval_rk4_step", [x, s, c, h, p], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], {"cse": True})


def _mapped(one: ca.Function, intervals: int, compile: bool) -> ca.Function:
    """One interval's function mapped over the mesh (mapping costs 0.15 ms a call:
    once per mesh size); with ``compile`` the interval's function, whatever the
    mesh, is compiled first (:mod:`armopt.compiled`): a call then costs a fifth."""
    return (compiled.one(one) if compile else one).map(intervals)


@functools.lru_cache(maxsize=32)
def _interval_errors(actuation: str, state_degree: int, torque_degree: int, samples: int, steps: int) -> ca.Function:
    """One interval's local error: its torque polynomial integrated from the state
    polynomial's start (:func:`_interval_integrator`) and compared with the state
    polynomial at ``samples + 1`` evenly spaced ``s``, in one function. (state
    coefficients (4 (degree + 1)), torque coefficients (2 (degree + 1)), h, p) ->
    (worst angle error [rad], worst rate error [rad/s], the sum of the integrated
    states and of the state coefficients: finite only where every one of them is,
    since ``fmax`` passes over a NaN)."""
    cx = ca.SX.sym("cx", 4 * (state_degree + 1))
    cu = ca.SX.sym("cu", 2 * (torque_degree + 1))
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    integrated = _interval_integrator(actuation, torque_degree, samples, steps)(cx[:4], cu, h, p)
    angle = rate = 0.0
    for k in range(samples + 1):
        s = k / samples
        value = cx[4 * state_degree : 4 * state_degree + 4]  # Horner, as the numpy polynomials evaluate
        for i in range(state_degree - 1, -1, -1):
            value = value * s + cx[4 * i : 4 * i + 4]
        error = ca.fabs(integrated[:, k] - value)
        angle, rate = ca.fmax(angle, ca.mmax(error[:2])), ca.fmax(rate, ca.mmax(error[2:]))
    # No common-subexpression pass: it cost 24 of the 30 ms this takes to build
    # (every fresh process and batch worker pays it) for 11% fewer instructions.
    return ca.Function("interval_errors", [cx, cu, h, p], [ca.vertcat(angle, rate, ca.sum1(ca.sum2(integrated)) + ca.sum1(cx))])


@functools.lru_cache(maxsize=64)
def _mapped_errors(actuation: str, state_degree: int, torque_degree: int, samples: int, steps: int, intervals: int, compile: bool = False) -> Buffered:
    return Buffered(_mapped(_interval_errors(actuation, state_degree, torque_degree, samples, steps), intervals, compile))


def local_errors(arm, trajectory: Trajectory, samples: int = 8, compile: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each interval's local error: (angle error [rad], rate error [rad/s]), shape (N,) each.

    Every interval is integrated from its own start state with its own torque
    polynomial (so a torque that jumps at a node is followed exactly), in one
    compiled call for all intervals (RK4, :data:`RK4_STEPS` steps between
    compared points; checked against DOP853 at RTOL/ATOL in the tests), and
    compared with the state polynomial at ``samples + 1`` points of each interval
    in the same call (:func:`_interval_errors`).
    ``compile``: that call compiled to C and kept in the cache (bit for bit the
    same numbers; default: where the cache serves, :func:`armopt.compiled.available`).
    """
    state, torque = trajectory.state_poly, trajectory.torque_poly
    h = np.diff(state.breaks)
    N = len(h)
    compile = compiled.available() if compile is None else compile
    errors = _mapped_errors(arm.actuation, state.coeffs.shape[1] - 1, torque.coeffs.shape[1] - 1, samples, RK4_STEPS, N, compile)
    out = errors(state.coeffs.reshape(N, -1).T, torque.coeffs.reshape(N, -1).T, h, arm.parameters)[0]
    if not np.all(np.isfinite(out)):
        return np.full(N, np.inf), np.full(N, np.inf)
    return out[0], out[1]


def local_errors_dop853(arm, trajectory: Trajectory, samples: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """:func:`local_errors` by SciPy's DOP853 at RTOL/ATOL: the reference the
    compiled RK4 is checked against (tests), about 8 ms a call at N = 50."""
    state, torque = trajectory.state_poly, trajectory.torque_poly
    h = np.diff(state.breaks)
    N = len(h)
    S = arm.actuation_matrix
    ode = dynamics.ode.map(N)
    p = arm.parameters

    def rate(s, y):
        x = y.reshape(N, 4)
        u = _piece_values(torque.coeffs, s) @ S.T
        return (np.asarray(ode(x.T, u.T, p)).T * h[:, None]).ravel()

    s_eval = np.linspace(0.0, 1.0, samples + 1)
    x0 = _piece_values(state.coeffs, 0.0)
    from scipy.integrate import solve_ivp  # the reference only: SciPy costs 0.3 s of import

    result = solve_ivp(rate, (0.0, 1.0), x0.ravel(), method="DOP853", rtol=RTOL, atol=ATOL, t_eval=s_eval)
    if not result.success or result.y.shape[1] != len(s_eval):
        return np.full(N, np.inf), np.full(N, np.inf)
    integrated = result.y.reshape(N, 4, len(s_eval))
    polynomial = np.stack([_piece_values(state.coeffs, s) for s in s_eval], axis=2)
    error = np.abs(integrated - polynomial)
    return error[:, :2].max(axis=(1, 2)), error[:, 2:].max(axis=(1, 2))


#: samples per interval of the dense obstacle check (exact distances at each)
OBSTACLE_SAMPLES = 40

#: the clearance [m] below which a plan collides (the audit's figure of issue 12)
CLEARANCE_TOLERANCE = 1e-4


def obstacle_contact(problem: Problem, trajectory: Trajectory, samples_per_interval: int = OBSTACLE_SAMPLES):
    """The smallest clearance along the scheme's interpolant and where (:class:`geometry.Contact`)."""
    if not problem.obstacles:
        return None
    t = trajectory.sample(samples_per_interval)
    return geometry.closest(problem, trajectory.state(t)[:, :2], t)


def audit(plan_problem: Problem, trajectory: Trajectory, goal: np.ndarray, samples_per_interval: int = 10) -> Audit:
    """Check a trajectory densely between the nodes and replay its torques (see :class:`Audit`)."""
    arm = plan_problem.arm
    limits = plan_problem.limits
    excess = {}
    if any(getattr(limits, kind) is not None for kind in ("torque", "velocity", "elbow", "angles")):
        t = trajectory.sample(samples_per_interval)
        x, tau = trajectory.state(t), trajectory.torque(t)
    if limits.torque is not None:
        excess["torque"] = float((np.abs(tau) - np.array(limits.torque)).max())
    if limits.velocity is not None:
        excess["velocity"] = float((np.abs(x[:, 2:]) - np.array(limits.velocity)).max())
    if limits.elbow is not None:
        theta = x[:, 1] - x[:, 0]
        excess["elbow"] = float(max((limits.elbow[0] - theta).max(), (theta - limits.elbow[1]).max()))
    if limits.angles is not None:
        ranges = np.array(limits.angles)
        excess["angles"] = float(np.maximum(ranges[:, 0] - x[:, :2], x[:, :2] - ranges[:, 1]).max())
    if limits.torque_rate is not None:
        rates = torque_rates(trajectory, samples_per_interval)
        excess["torque_rate"] = float((np.abs(rates) - np.array(limits.torque_rate)).max())
    contact = obstacle_contact(plan_problem, trajectory)
    if contact is not None:
        excess["obstacle"] = -contact.clearance
    violations = {kind: max(0.0, value) for kind, value in excess.items()}
    compile = compiled.serves(plan_problem.transcription.jit)
    angle_errors, rate_errors = local_errors(arm, trajectory, compile=compile)
    local = np.maximum(angle_errors, rate_errors * np.diff(trajectory.state_poly.breaks))
    replay = Deferred(_replay, arm, trajectory, np.asarray(goal, dtype=float), compile)
    result = Audit(
        max_defect=Deferred(_max_defect, arm, trajectory, samples_per_interval, compile),
        violations=violations,
        replay_error=Deferred(_replay_error, replay, slice(0, 2)),
        replay_velocity_error=Deferred(_replay_error, replay, slice(2, 4)),
        samples_per_interval=samples_per_interval,
        local_errors=local,
        tolerance=plan_problem.transcription.tolerance,
        thresholds=thresholds(plan_problem),
        contact=contact,
    )
    result.warnings = _warnings(result)
    return result


def _max_defect(arm, trajectory: Trajectory, samples_per_interval: int, compile: bool = False) -> float:
    """The largest ``|xdot_interp - f(x, tau)|`` over the audit's samples
    (:meth:`Trajectory.sample`: each interval's ``samples_per_interval`` points
    from its start, and the plan's end), one call for all intervals
    (:func:`_defect_kernel`)."""
    state, torque = trajectory.state_poly, trajectory.torque_poly
    N = len(state.breaks) - 1
    kernel = _mapped_defect(arm.actuation, state.coeffs.shape[1] - 1, torque.coeffs.shape[1] - 1, samples_per_interval, N, compile)
    h = np.diff(state.breaks)
    worst = kernel(state.coeffs.reshape(N, -1).T, torque.coeffs.reshape(N, -1).T, h, arm.parameters)[0]
    return float(max(worst[0].max(), worst[1, -1]))


@functools.lru_cache(maxsize=32)
def _defect_kernel(actuation: str, state_degree: int, torque_degree: int, samples: int) -> ca.Function:
    """One interval's largest ``|xdot_interp - f(x_interp, S tau_interp)|`` at
    ``s = 0, 1/samples, ..., (samples - 1)/samples``, and the same at ``s = 1``
    (the plan's end, for the last interval): (state coefficients (4 (degree + 1)),
    torque coefficients (2 (degree + 1)), h, p) -> (2,)."""
    cx = ca.SX.sym("cx", 4 * (state_degree + 1))
    cu = ca.SX.sym("cu", 2 * (torque_degree + 1))
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    S = ca.DM(dynamics.actuation_matrix(actuation))

    def defect(s: float):
        x = sum(cx[4 * i : 4 * i + 4] * s**i for i in range(state_degree + 1))
        xdot = sum(i * cx[4 * i : 4 * i + 4] * s ** (i - 1) for i in range(1, state_degree + 1)) / h
        tau = sum(cu[2 * i : 2 * i + 2] * s**i for i in range(torque_degree + 1))
        return ca.mmax(ca.fabs(xdot - dynamics.ode(x, ca.mtimes(S, tau), p)))

    inside = [defect(k / samples) for k in range(samples)]
    worst = inside[0]
    for value in inside[1:]:
        worst = ca.fmax(worst, value)
    return ca.Function("interval_defect", [cx, cu, h, p], [ca.vertcat(worst, defect(1.0))], {"cse": True})


@functools.lru_cache(maxsize=64)
def _mapped_defect(actuation: str, state_degree: int, torque_degree: int, samples: int, intervals: int, compile: bool = False) -> Buffered:
    return Buffered(_mapped(_defect_kernel(actuation, state_degree, torque_degree, samples), intervals, compile))


def _replay(arm, trajectory: Trajectory, goal: np.ndarray, compile: bool = False) -> np.ndarray:
    """The state error at the goal when the plan's torques are replayed open loop
    from its start, through RK4 at a step far below the mesh's."""
    N = len(trajectory.state_poly.breaks) - 1
    steps = max(400, 8 * N)
    times = np.linspace(0.0, trajectory.duration, steps + 1)
    x0 = trajectory.state(np.array([0.0]))[0]
    end = integrate_torques(arm, x0, times, trajectory.torque, substeps=1, compile=compile)[-1]
    return np.abs(end - goal)


def _replay_error(replay: Deferred, rows: slice) -> float:
    # The angle and rate errors share one replay: the first to be read runs it.
    return float(replay()[rows].max())


def _warnings(audit: Audit) -> list[str]:
    """The findings in words, worst first: violations, then accuracy."""
    out = []
    for kind, value in audit.violated.items():
        out.append(
            f"{kind} limit violated between the nodes by {value:.3g} {UNITS[kind]} "
            f"(threshold {audit.thresholds[kind]:.3g} {UNITS[kind]})"
        )
    if not audit.accurate:
        bad = int(np.sum(audit.local_errors > audit.tolerance))
        out.append(
            f"inaccurate: local error {audit.local_error:.3g} rad exceeds the tolerance {audit.tolerance:.3g} rad "
            f"on {bad} of {len(audit.local_errors)} intervals"
        )
    return out
