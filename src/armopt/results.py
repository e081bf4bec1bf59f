"""Result files: ``summary.json``, ``trajectory.csv`` and friends, written atomically.

Every file is written to a temporary name in its folder and renamed into place,
so a crash never leaves a half-written file. Non-finite numbers are written as
JSON ``null`` (and empty CSV cells): never ``NaN``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .planner import Plan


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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes it private; results are ordinary files
        with os.fdopen(handle, "w", newline="") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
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


def summary(plan: Plan) -> dict:
    """The fields of ``summary.json`` (docs/interface: name, status, success, cost, ...)."""
    problem = plan.problem
    audit = plan.audit
    return {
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
        "intervals": plan.intervals,
        "degree": plan.degree,
        "actuation": problem.arm.actuation,
        "arm": {"lengths": list(problem.arm.lengths), "masses": list(problem.arm.masses), "gravity": problem.arm.gravity},
        "start_xy": problem.arm.fk(plan.q[0]).tolist(),
        "goal_xy": problem.arm.fk(plan.q[-1]).tolist(),
        "max_defect": audit.max_defect if audit else None,
        "max_violation": audit.max_violation if audit else None,
        "violations": audit.violations if audit else {},
        "replay_error": audit.replay_error if audit else None,
        "replay_velocity_error": audit.replay_velocity_error if audit else None,
        "solver_status": plan.solver_status,
        "verdict": audit.verdict if audit else None,
        "warnings": list(plan.warnings),
        "tolerance": audit.tolerance if audit else problem.transcription.tolerance,
        "local_error": audit.local_error if audit else None,
        "violation_thresholds": audit.thresholds if audit else {},
        "units": {"local_error": "rad", "replay_error": "rad", "replay_velocity_error": "rad/s", "tolerance": "rad",
                  "violations": {"torque": "N m", "velocity": "rad/s", "elbow": "rad", "obstacle": "m"}},
        "refinement": plan.refinement,
        "peak_torque": np.abs(plan.trajectory.torque(plan.trajectory.sample(10))).max(axis=0).tolist(),
        "start_q": plan.q[0].tolist(),
        "goal_q": plan.q[-1].tolist(),
        "turn": list(plan.winding),
        "class": list(plan.winding),
        "best_start": plan.best_start,
        "starts": [vars(s) for s in plan.starts],
        "distinct_optima": plan.search.distinct if plan.search is not None and plan.search.optima else len(plan.distinct_optima()),
        "search": plan.search.to_dict() if plan.search is not None else None,
    }


def trajectory_table(plan: Plan) -> np.ndarray:
    """The rows of ``trajectory.csv``: shape (N + 1, 9), columns as TRAJECTORY_HEADER."""
    return np.hstack([plan.t[:, None], plan.q, plan.qd, plan.tau, plan.problem.arm.fk_many(plan.q)])


def _table_text(header: list[str], table: np.ndarray) -> str:
    if not np.all(np.isfinite(table)):  # the general writer leaves non-finite cells empty
        return csv_text(header, table.tolist())
    row = ",".join(["%.12g"] * table.shape[1])
    return ",".join(header) + "\n" + "".join(row % tuple(r) + "\n" for r in table.tolist())


TRAJECTORY_HEADER = ["t", "q1", "q2", "qd1", "qd2", "tau1", "tau2", "x", "y"]


def write_plan(plan: Plan, folder: Path, extra: dict | None = None) -> dict:
    """Write ``summary.json`` (with ``extra`` fields) and ``trajectory.csv`` of ``plan``
    into ``folder``; returns the summary."""
    folder = Path(folder)
    data = summary(plan)
    data.update(extra or {})
    write_text_atomic(folder / "trajectory.csv", _table_text(TRAJECTORY_HEADER, trajectory_table(plan)))
    write_json(folder / "summary.json", data)
    return data
