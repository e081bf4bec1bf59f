"""Replaying a plan under each controller in closed loop, and how well it is followed."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import controllers as ctl
from .plan import Plan
from .simulate import ENGINES, Run, simulate

#: An end-effector error below this [m] counts as settled.
SETTLE_TOLERANCE = 1e-3
#: The default of ``tracking.max_rms_m`` [m]: a controller whose RMS error exceeds it fails.
MAX_RMS_M = 0.005


@dataclass
class TrackingResult:
    kind: str
    label: str
    rms_error_m: float
    max_error_m: float
    final_error_m: float
    settle_time_s: float | None
    effort: float
    peak_torque: list
    saturated_time_s: float
    warnings: list = field(default_factory=list)
    engine: str = "builtin"
    #: the RMS error [m] above which the controller fails (``tracking.max_rms_m``)
    max_rms_m: float = MAX_RMS_M
    #: why the controller fails (divergence, or the RMS error over its threshold); None if it passes
    failure: str | None = None
    run: Run | None = None
    desired_xy: np.ndarray | None = None
    actual_xy: np.ndarray | None = None

    @property
    def passed(self) -> bool:
        return self.failure is None

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "label": self.label,
            "status": "ok" if self.passed else "failed",
            "failure": self.failure,
            "max_rms_m": self.max_rms_m,
            "rms_error_m": self.rms_error_m,
            "max_error_m": self.max_error_m,
            "final_error_m": self.final_error_m,
            "settle_time_s": self.settle_time_s,
            "effort": self.effort,
            "peak_torque": self.peak_torque,
            "saturated_time_s": self.saturated_time_s,
            "warnings": self.warnings,
            "engine": self.engine,
        }


def reference(plan: Plan, times: np.ndarray) -> np.ndarray:
    """Reference rows (n, 12) at ``times``: the plan, then holding the goal."""
    arm = plan.problem.arm
    traj = plan.trajectory
    clipped = np.minimum(times, plan.duration)
    state, rate, tau = traj.state(clipped), traj.state_rate(clipped), traj.torque(clipped)
    after = times > plan.duration
    if np.any(after):  # hold the goal at rest, against gravity
        state[after] = np.concatenate([plan.q[-1], np.zeros(2)])
        rate[after] = 0.0
        tau[after] = arm.gravity_torques(plan.q[-1])
    q, qd = state[:, :2], state[:, 2:]
    xy, xyd = arm.fk_many(q), arm.ee_velocity_many(q, qd)
    return np.hstack([q, qd, rate[:, 2:], tau, xy, xyd])


def controllers_of(plan: Plan) -> list:
    tracking = plan.problem.tracking
    if tracking is None or not tracking.controllers:
        return list(ctl.DEFAULTS)
    return [ctl.from_spec(spec) for spec in tracking.controllers]


def engines_of(engine) -> tuple[str, ...]:
    """``"builtin"``, ``"mujoco"``, ``"both"`` or a sequence of engines, as a tuple."""
    names = ENGINES if engine == "both" else ((engine,) if isinstance(engine, str) else tuple(engine))
    for name in names:
        if name not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)} or both, got {name!r}")
    return names


def track(
    plan: Plan, controller_list=None, rate_hz=None, plant=None, disturbance=None, settle=None, noise=None, seed=None, engine=None
) -> list[TrackingResult]:
    """Replay ``plan`` under each controller; arguments default to the problem's ``tracking``.

    ``engine``: the simulator that steps the plant, ``"builtin"`` or ``"mujoco"``
    (default: ``tracking.engine``, else builtin), or ``"both"`` (or a sequence)
    for each controller under each engine in turn, side by side.
    """
    problem = plan.problem
    spec = problem.tracking
    if engine is None:
        engine = spec.engine if spec else "builtin"
    engines = engines_of(engine)
    rate_hz = rate_hz or (spec.rate_hz if spec else 1000.0)
    settle = settle if settle is not None else (spec.settle if spec else 0.5)
    noise = noise if noise is not None else (spec.noise if spec else 0.0)
    seed = seed if seed is not None else (spec.seed if spec else 0)
    if plant is None:
        plant = problem.arm.replace(**dict(spec.plant)) if spec and spec.plant else problem.arm
    disturbance = disturbance if disturbance is not None else (spec.disturbance if spec else None)
    controller_list = controllers_of(plan) if controller_list is None else controller_list

    dt = 1.0 / rate_hz
    ticks = int(np.ceil((plan.duration + settle) / dt))
    times = np.arange(ticks) * dt
    ref = reference(plan, times)
    forces = np.zeros((ticks, 2))
    if disturbance is not None:
        on = (times >= disturbance.start) & (times < disturbance.start + disturbance.duration)
        forces[on] = disturbance.force
    rng = np.random.default_rng(seed)
    sensor = np.zeros((ticks, 4))
    if noise > 0:
        sensor[:, :2] = rng.normal(0.0, noise, (ticks, 2))
        sensor[:, 2:] = rng.normal(0.0, noise * rate_hz / 10, (ticks, 2))  # differentiated, filtered
    tau_max = problem.limits.torque
    x0 = problem.start.state
    configurations = plan.q[:: max(1, len(plan.q) // 20)]
    max_rms = spec.max_rms_m if spec else MAX_RMS_M
    results = []
    for controller in controller_list:
        # The exact stability test of the sampled loop (no safety factor): it
        # warns only where the linearised loop is unstable.
        warnings = ctl.stability_limit(controller, problem.arm, configurations, dt, safety=1.0)
        for name in engines:
            run = simulate(controller, problem.arm, plant, x0, ref, dt, tau_max, forces, sensor, engine=name, obstacles=problem.obstacles)
            extra = [f"the arm touched an obstacle in MuJoCo for {run.contact_ticks * dt:.3g} s"] if run.contact_ticks else []
            results.append(_metrics(plan, controller, run, times, warnings + extra, tau_max, dt, max_rms))
    return results


def _metrics(plan, controller, run: Run, times, warnings, tau_max, dt, max_rms=MAX_RMS_M) -> TrackingResult:
    arm = plan.problem.arm
    # the state after each tick, against the reference at the next tick's time
    actual = arm.fk_many(run.x[1:, :2])
    t_after = times + dt
    desired = reference(plan, t_after)[:, 8:10]
    error = np.hypot(*(actual - desired).T)
    finite = np.all(np.isfinite(run.x))
    failure = None
    if not finite or not np.all(np.isfinite(error)) or error.max() > 10 * sum(arm.lengths):
        failure = "the closed loop diverged"
        warnings = warnings + [failure]
    error = np.where(np.isfinite(error), error, np.inf)
    rms = float(np.sqrt(np.mean(error**2))) if finite else float("inf")
    if failure is None and not rms <= max_rms:
        failure = f"RMS error {rms * 1e3:.3g} mm exceeds tracking.max_rms_m = {max_rms * 1e3:.3g} mm"
        warnings = warnings + [failure]
    after = t_after > plan.duration
    settle_time = None
    if np.any(after):
        late = error[after]
        above = np.nonzero(late > SETTLE_TOLERANCE)[0]
        if len(above) == 0:
            settle_time = 0.0
        elif above[-1] < len(late) - 1:
            settle_time = float(t_after[after][above[-1] + 1] - plan.duration)
    saturated = 0.0
    if tau_max is not None:
        saturated = float(np.sum(np.any(np.abs(run.tau) >= np.array(tau_max) * (1 - 1e-9), axis=1)) * dt)
    return TrackingResult(
        kind=controller.kind,
        label=controller.label() + ("" if run.engine == "builtin" else f" [{run.engine}]"),
        rms_error_m=rms,
        max_error_m=float(error.max()),
        final_error_m=float(error[-1]),
        settle_time_s=settle_time,
        effort=float(np.sum(run.tau**2) * dt) if finite else float("inf"),
        peak_torque=np.abs(run.tau).max(axis=0).tolist() if finite else [float("inf")] * 2,
        saturated_time_s=saturated,
        warnings=warnings,
        engine=run.engine,
        max_rms_m=max_rms,
        failure=failure,
        run=run,
        desired_xy=desired,
        actual_xy=actual,
    )
