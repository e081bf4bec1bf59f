"""Result files: ``summary.json``, ``trajectory.csv`` and friends, written atomically.

Every file is written to a temporary name in its folder and renamed into place,
so a crash never leaves a half-written file. Non-finite numbers are written as
JSON ``null`` (and empty CSV cells): never ``NaN``.
"""

from __future__ import annotations

import csv
import errno
import io
import itertools
import json
import math
import os
from pathlib import Path

import numpy as np

from .audit import UNITS, torque_rates
from .plan import Plan


def _clean(value):
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename. An OSError
    always names ``path`` (a full disk's bare ``No space left on device`` does not)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in its folder and a
    rename. An OSError names ``path``, not the temporary (which is removed)."""
    path = Path(path)
    try:
        _write_bytes_atomic(path, data)
    except OSError as error:
        if error.filename:
            raise  # it names a file of the user's (a folder that cannot be made)
        raise OSError(error.errno, error.strerror or str(error), str(path)) from None


_TEMPORARIES = itertools.count()


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = None
    try:
        # The temporary is named here and opened exclusively with mode 0o666, so that
        # the umask makes it an ordinary file (mkstemp's is private: it needed a chmod).
        for _ in range(100):
            name = path.parent / f".{path.name}.{os.getpid()}.{next(_TEMPORARIES)}.{os.urandom(3).hex()}.tmp"
            try:
                handle = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
            except FileExistsError:
                continue
            temporary = name
            break
        else:
            raise FileExistsError(errno.EEXIST, "no free temporary name")
        try:
            stream = os.fdopen(handle, "wb")
        except BaseException:
            os.close(handle)
            raise
        with stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException as error:
        if temporary is not None:
            try:
                os.unlink(temporary)
            except FileNotFoundError:
                pass
        if isinstance(error, OSError):  # about the temporary, so about ``path``: the caller names it
            raise OSError(error.errno, error.strerror or str(error)) from None
        raise


def write_json(path: Path, data) -> None:
    write_text_atomic(path, json.dumps(_clean(data), indent=2, allow_nan=False) + "\n")


def csv_text(header: list[str], rows) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if isinstance(v, float) and not math.isfinite(v) else (f"{v:.12g}" if isinstance(v, float) else v) for v in row])
    return buffer.getvalue()


def _angle_extent(plan: Plan, t: np.ndarray) -> list:
    """``[[q1 lowest, q1 highest], [q2 lowest, q2 highest]]`` [rad] along the state
    polynomial at the times ``t``."""
    q = plan.trajectory.state(t)[:, :2]
    return [[float(q[:, i].min()), float(q[:, i].max())] for i in range(2)]


def summary(plan: Plan) -> dict:
    """The fields of ``summary.json`` (docs/interface: name, status, success, cost, ...)."""
    problem = plan.problem
    audit = plan.audit
    ends_xy = problem.arm.fk_many(np.vstack([plan.q[0], plan.q[-1]])).tolist()  # one call for both
    dense = plan.trajectory.sample(10)
    return {
        **_phases_summary(plan),
        "name": problem.name,
        "source": problem.source,
        "status": plan.status,
        "success": plan.success,
        "message": plan.message,
        "cost": plan.cost,
        "effort": plan.effort,
        "duration": plan.duration,
        "solve_time_s": plan.solve_time_s,
        "build_time_s": plan.build_time_s,
        "iterations": plan.iterations,
        "solver": plan.solver,
        "jit": plan.jit,
        "fallback": plan.fallback,
        "method": plan.method,
        # Hermite-Simpson's midpoint states: expressions or variables (transcription.form)
        "form": _form(plan),
        "intervals": plan.intervals,
        "degree": plan.degree,
        "actuation": problem.arm.actuation,
        "arm": {"lengths": list(problem.arm.lengths), "masses": list(problem.arm.masses), "gravity": problem.arm.gravity, "link_radius": list(problem.arm.link_radius),
                "payload": {"mass": problem.arm.payload[0], "inertia": problem.arm.payload[1]}},
        "start_xy": ends_xy[0],
        "goal_xy": ends_xy[1],
        "max_defect": audit.max_defect if audit else None,
        "max_violation": audit.max_violation if audit else None,
        "violations": audit.violations if audit else {},
        "replay_error": audit.replay_error if audit else None,
        "replay_velocity_error": audit.replay_velocity_error if audit else None,
        # the smallest clearance [m] from the obstacles along the interpolant, and where
        "clearance": (
            {"clearance_m": audit.contact.clearance, "body": audit.contact.body, "obstacle": audit.contact.obstacle, "time_s": audit.contact.time}
            if audit and audit.contact is not None
            else None
        ),
        "collision": problem.collision,
        "solver_status": plan.solver_status,
        "verdict": audit.verdict if audit else None,
        "warnings": list(plan.warnings),
        "tolerance": audit.tolerance if audit else problem.transcription.tolerance,
        "local_error": audit.local_error if audit else None,
        "violation_thresholds": audit.thresholds if audit else {},
        "units": {"local_error": "rad", "replay_error": "rad", "replay_velocity_error": "rad/s", "tolerance": "rad",
                  "violations": dict(UNITS), "peak_torque_rate": "N m/s", "angle_extent": "rad"},
        "refinement": plan.refinement,
        "peak_torque": np.abs(plan.trajectory.torque(dense)).max(axis=0).tolist(),
        # the largest |d tau_i / dt| of the torque polynomials [N m/s], and each angle's extent [rad] along the plan
        "peak_torque_rate": np.abs(torque_rates(plan.trajectory)).max(axis=0).tolist(),
        "angle_extent": _angle_extent(plan, dense),
        "start_q": plan.q[0].tolist(),
        "goal_q": plan.q[-1].tolist(),
        "turn": list(plan.winding),
        "class": list(plan.winding),
        "best_start": plan.best_start,
        "starts": [vars(s) for s in plan.starts],
        "distinct_optima": plan.search.distinct if plan.search is not None and plan.search.optima else len(plan.distinct_optima()),
        "search": plan.search.to_dict() if plan.search is not None else None,
    }


def _form(plan: Plan) -> str | None:
    """``compressed`` or ``separated`` for Hermite-Simpson (docs/transcription.md), else None."""
    if plan.method != "hermite-simpson" or plan.structure is None:
        return None
    return "compressed" if plan.structure.compressed else "separated"


def _phases_summary(plan: Plan) -> dict:
    """With via points or goals: ``via`` (each point's time passed [s] and miss [m]),
    or ``goals`` and ``segments`` (start, arrival and end [s], effort, cost, cost share)."""
    from .phases import summary as phases_summary

    return phases_summary(plan)


def trajectory_table(plan: Plan) -> np.ndarray:
    """The rows of ``trajectory.csv``: shape (N + 1, 9), columns as TRAJECTORY_HEADER."""
    return np.hstack([plan.t[:, None], plan.q, plan.qd, plan.tau, plan.problem.arm.fk_many(plan.q)])


def _table_text(header: list[str], table: np.ndarray) -> str:
    if not np.all(np.isfinite(table)):  # the general writer leaves non-finite cells empty
        return csv_text(header, table.tolist())
    row = ",".join(["%.12g"] * table.shape[1])
    return ",".join(header) + "\n" + "".join(row % tuple(r) + "\n" for r in table.tolist())


TRAJECTORY_HEADER = ["t", "q1", "q2", "qd1", "qd2", "tau1", "tau2", "x", "y"]


#: Every file that armopt's commands write into a plan folder (solve, track,
#: --sample-rate, --animate, --report): a new plan written there first removes
#: the earlier plan's (:func:`clear_plan_outputs`), so that no file in the
#: folder (a tracking table, an animation, the alternatives, a report) is of
#: another plan. Measured: ``track`` then ``solve --local --report`` into one
#: folder gave a report of the local plan with the global plan's tracking table
#: and animation, and ``armopt plot`` redrew the old tracking.
PLAN_OUTPUTS = (
    "summary.json", "trajectory.csv", "plan.npz", "sampled.csv", "sampled.npz",
    "joints.png", "workspace.png", "alternatives.png", "animation.gif", "report.html",
    "tracking.json", "tracking.npz", "tracking_paths.png", "tracking_error.png",
)


def clear_plan_outputs(folder: Path, keep: tuple = ()) -> None:
    """Remove the files of :data:`PLAN_OUTPUTS` but ``keep`` from ``folder``
    (armopt's own names only: anything else in it stays)."""
    for name in PLAN_OUTPUTS:
        if name not in keep:
            (Path(folder) / name).unlink(missing_ok=True)


def write_plan(plan: Plan, folder: Path, extra: dict | None = None) -> dict:
    """Write ``summary.json`` (with ``extra`` fields), ``trajectory.csv`` and
    ``plan.npz`` (:func:`write_plan_arrays`) of ``plan`` into ``folder``, each
    replacing its earlier one atomically, then remove the earlier plan's other
    files (:func:`clear_plan_outputs`); returns the summary."""
    folder = Path(folder)
    data = summary(plan)
    data.update(extra or {})
    write_text_atomic(folder / "trajectory.csv", _table_text(TRAJECTORY_HEADER, trajectory_table(plan)))
    write_json(folder / "summary.json", data)
    write_plan_arrays(plan, folder)
    clear_plan_outputs(folder, keep=("summary.json", "trajectory.csv", "plan.npz"))
    return data


# ---------------------------------------------------------------------- arrays (.npz)
def write_npz_atomic(path: Path, **arrays) -> Path:
    """``numpy.savez`` made in memory and written atomically (:func:`write_bytes_atomic`).
    Uncompressed: a plan's arrays (floats) compress by 7% (14.4 against 13.3 kB
    at N = 50) for three times the writing time, which a batch pays for every
    problem. In memory: the zip archive's many small writes to a file took 0.37
    ms a plan, 0.14 ms to a buffer."""
    path = Path(path)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())
    return path


def write_plan_arrays(plan: Plan, folder: Path) -> Path:
    """``plan.npz``: the nodes and the scheme's own interpolant (its piecewise
    polynomials' breaks and coefficients, see :mod:`armopt.trajectory`), so that
    the plan can be redrawn and resampled without solving again."""
    traj = plan.trajectory
    return write_npz_atomic(
        Path(folder) / "plan.npz",
        t=plan.t, q=plan.q, qd=plan.qd, tau=plan.tau,
        state_breaks=traj.state_poly.breaks, state_coeffs=traj.state_poly.coeffs,
        torque_breaks=traj.torque_poly.breaks, torque_coeffs=traj.torque_poly.coeffs,
    )


SAMPLED_HEADER = ["t", "q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2", "x", "y"]


def sample_plan(plan: Plan, rate_hz: float) -> dict:
    """The plan at ``t_k = k / rate_hz`` (k = 0 ... floor(T rate_hz)), from the scheme's
    own interpolant (``plan.trajectory``): t [s], q [rad], qd [rad/s], qdd [rad/s^2],
    tau motor torques [N m], xy end-effector point [m]. The end time T is appended
    when it is not on the grid."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"--sample-rate: expected a rate > 0 [Hz], got {rate_hz:g}")
    count = int(math.floor(plan.duration * rate_hz + 1e-9))
    t = np.arange(count + 1) / rate_hz
    if plan.duration - t[-1] > 1e-9 * max(1.0, plan.duration):
        t = np.append(t, plan.duration)
    traj = plan.trajectory
    state, rate = traj.state(t), traj.state_rate(t)
    return {
        "t": t, "q": state[:, :2], "qd": state[:, 2:], "qdd": rate[:, 2:], "tau": traj.torque(t),
        "xy": plan.problem.arm.fk_many(state[:, :2]), "rate_hz": np.float64(rate_hz),
    }


def write_samples(plan: Plan, folder: Path, rate_hz: float) -> list[Path]:
    """``sampled.csv`` (columns SAMPLED_HEADER) and ``sampled.npz`` (the arrays of
    :func:`sample_plan`) in ``folder``."""
    folder = Path(folder)
    data = sample_plan(plan, rate_hz)
    table = np.hstack([data["t"][:, None], data["q"], data["qd"], data["qdd"], data["tau"], data["xy"]])
    write_text_atomic(folder / "sampled.csv", _table_text(SAMPLED_HEADER, table))
    return [folder / "sampled.csv", write_npz_atomic(folder / "sampled.npz", **data)]


def write_tracking_arrays(results, folder: Path) -> Path:
    """``tracking.npz``: the closed-loop time series of every controller, stacked on
    the first axis in the order of ``tracking.json``: ``t`` (n + 1,) [s]; ``x``
    (controllers, n + 1, 4) [rad, rad, rad/s, rad/s]; ``tau`` (controllers, n, 2)
    motor torques [N m] held over [t_k, t_k+1); ``actual_xy``, ``desired_xy``
    (controllers, n, 2) [m] and ``error_m`` (controllers, n) after each tick."""
    return write_npz_atomic(
        Path(folder) / "tracking.npz",
        t=results[0].run.t,
        x=np.stack([r.run.x for r in results]),
        tau=np.stack([r.run.tau for r in results]),
        actual_xy=np.stack([r.actual_xy for r in results]),
        desired_xy=np.stack([r.desired_xy for r in results]),
        error_m=np.stack([np.hypot(*(r.actual_xy - r.desired_xy).T) for r in results]),
        labels=np.array([r.label for r in results]),
        kinds=np.array([r.kind for r in results]),
    )


# ---------------------------------------------------------------------- reading back
def _problem_of(summary: dict, folder: Path):
    """The problem a plan folder answers, loaded again from its source file (or sweep)."""
    from .errors import ProblemError
    from .problem import load_problem
    from .sweep import load_points

    source = summary.get("source") or ""
    file, _, point = source.partition("[")
    path = Path(file)
    if not file or not path.is_file():
        raise ProblemError(f"{folder}: the problem file {file or '?'} is not there any more (run from where it was solved)")
    if point:
        name = point.rstrip("]")
        match = [p for p in load_points(path) if p.name == name and p.problem is not None]
        if not match:
            raise ProblemError(f"{folder}: {path} has no point named {name} any more")
        return match[0].problem
    return load_problem(path).with_changes(name=summary.get("name"))


def _winding(turn) -> tuple:
    """summary.json's ``turn``: a list per joint (a single number in older files)."""
    if isinstance(turn, (list, tuple)):
        return tuple(int(v) for v in turn)
    return (0, int(turn or 0))


def read_plan(folder: Path) -> Plan:
    """A :class:`Plan` from a folder that ``solve`` wrote (summary.json, plan.npz), with
    its problem loaded again from the source file; raises ``ProblemError``."""
    from .errors import ProblemError
    from .audit import Audit
    from .plan import StartOutcome
    from .trajectory import PiecewisePolynomial, Trajectory

    folder = Path(folder)
    try:
        data = json.loads((folder / "summary.json").read_text())
        arrays = np.load(folder / "plan.npz")
    except (OSError, ValueError) as error:
        raise ProblemError(f"{folder}: not a plan folder (summary.json and plan.npz): {error.__class__.__name__}") from None
    problem = _problem_of(data, folder)
    nan = float("nan")

    def number(key):
        value = data.get(key)
        return nan if value is None else float(value)

    audit = None
    if data.get("max_defect") is not None:
        audit = Audit(number("max_defect"), dict(data.get("violations") or {}), number("replay_error"),
                      number("replay_velocity_error"), 0)
    trajectory = Trajectory(
        PiecewisePolynomial(arrays["state_breaks"], arrays["state_coeffs"]),
        PiecewisePolynomial(arrays["torque_breaks"], arrays["torque_coeffs"]),
    )
    return Plan(
        problem=problem, status=data["status"], success=bool(data["success"]), message=data.get("message") or "",
        cost=number("cost"), effort=number("effort"), duration=number("duration"),
        t=arrays["t"], q=arrays["q"], qd=arrays["qd"], tau=arrays["tau"], trajectory=trajectory,
        iterations=int(data.get("iterations") or 0), build_time_s=number("build_time_s"),
        solve_time_s=number("solve_time_s"), solver=data.get("solver") or "", method=data.get("method") or "",
        intervals=int(data.get("intervals") or len(arrays["t"]) - 1), degree=data.get("degree"), audit=audit,
        starts=[StartOutcome(**s) for s in data.get("starts") or []], best_start=data.get("best_start") or "",
        fallback=data.get("fallback"), winding=_winding(data.get("turn")),
        # via points or goals: where each was passed, for the figures
        phases={k: data[k] for k in ("via", "goals", "segments") if data.get(k) is not None} or None,
        compiled=bool(data.get("jit", False)),
    )


def read_tracking(folder: Path):
    """The ``TrackingResult`` list of a folder that ``track`` wrote (tracking.json and
    tracking.npz), or ``None`` if it has none."""
    from .simulate import Run
    from .tracking import TrackingResult

    folder = Path(folder)
    if not (folder / "tracking.json").exists() or not (folder / "tracking.npz").exists():
        return None
    entries = json.loads((folder / "tracking.json").read_text())
    arrays = np.load(folder / "tracking.npz")
    results = []
    for i, entry in enumerate(entries):
        fields = {k: entry.get(k) for k in ("kind", "label", "rms_error_m", "max_error_m", "final_error_m",
                                            "settle_time_s", "effort", "peak_torque", "saturated_time_s")}
        fields = {k: (float("inf") if v is None and k.endswith(("_m", "effort")) else v) for k, v in fields.items()}
        results.append(TrackingResult(
            **fields, warnings=entry.get("warnings") or [],
            run=Run(t=arrays["t"], x=arrays["x"][i], tau=arrays["tau"][i]),
            desired_xy=arrays["desired_xy"][i], actual_xy=arrays["actual_xy"][i],
        ))
    return results
