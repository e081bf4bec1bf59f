"""Human-readable text: what the command line prints."""

from __future__ import annotations

import numpy as np

from .arm import Arm


def _fmt(values, unit: str = "") -> str:
    return "(" + ", ".join(f"{v:+.4f}" for v in np.ravel(values)) + ")" + (f" {unit}" if unit else "")


def describe_model(arm: Arm, point, elbow: str = "positive") -> str:
    """FK, IK, statics and dynamics of ``arm`` at the IK solution of ``point``."""
    q = arm.ik(point, elbow)
    other = arm.ik(point, "negative" if elbow == "positive" else "positive")
    qd = np.array([0.5, -0.3])
    lines = [
        f"arm: lengths {arm.lengths} m, masses {arm.masses} kg, gravity {arm.gravity} m/s^2, {arm.actuation} actuation"
        + (f", payload {arm.payload[0]:g} kg, {arm.payload[1]:g} kg m^2" if any(arm.payload) else ""),
        f"reachable annulus: {arm.reach[0]:g} <= r <= {arm.reach[1]:g} m",
        f"ik{tuple(float(v) for v in point)} {elbow} elbow: q = {_fmt(q, 'rad')}  (other branch {_fmt(other, 'rad')})",
        f"fk(q) = {_fmt(arm.fk(q), 'm')}",
        "jacobian J(q) = " + np.array2string(arm.jacobian(q), precision=4),
        f"holding torques against gravity: {_fmt(arm.gravity_torques(q), 'N m')}",
        f"torques to push with F = (0, -10) N: {_fmt(arm.static_torques(q, (0.0, -10.0)), 'N m')}",
        "mass matrix M(q) = " + np.array2string(arm.mass_matrix(q), precision=4),
        f"at qd = {_fmt(qd, 'rad/s')}: c(q, qd) = {_fmt(arm.bias(q, qd), 'N m')}, "
        f"energy K + V = {arm.energy(q, qd):.4f} J",
        f"forward dynamics with zero torque: qdd = {_fmt(arm.forward_dynamics(q, qd, (0, 0)), 'rad/s^2')}",
    ]
    return "\n".join(lines)


def _g(value, digits=4) -> str:
    """``value`` to ``digits`` figures; ``-`` for none or NaN, ``inf`` for an
    infinite one (a replay or a local error that diverged)."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "-"
    if isinstance(value, float) and np.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.{digits}g}"


def describe_plan(plan, folder=None) -> str:
    """A short human summary of a plan and its audit."""
    audit = plan.audit
    searched = plan.search is not None and plan.search.mode == "global" and bool(plan.search.optima)
    lines = [
        f"{plan.problem.name}: {plan.status} ({plan.message})",
        f"  cost {_g(plan.cost, 8)}   effort {_g(plan.effort, 8)} N^2 m^2 s   duration {_g(plan.duration)} s",
        f"  {plan.method} N={plan.intervals}{f' degree {plan.degree}' if plan.degree else ''}, {plan.solver}"
        f"{' (compiled functions)' if plan.jit else ''}: "
        + (
            f"{plan.iterations} iterations to refine the best start; solver time of all starts {plan.solve_time_s * 1e3:.0f} ms "
            f"(summed over the workers), build {plan.build_time_s * 1e3:.0f} ms"
            if searched
            else f"{plan.iterations} iterations, solve {plan.solve_time_s * 1e3:.1f} ms, build {plan.build_time_s * 1e3:.0f} ms"
        ),
    ]
    if plan.fallback:
        lines.append(f"  fallback: {plan.fallback}")
    report = plan.search
    refined = bool(plan.refinement) and len(plan.refinement["meshes"]) > 1
    if report is not None and report.mode == "global" and report.optima:
        lines.append(
            f"  global search: {report.starts_run} starts ran"
            + (f" (the default's {report.core_starts}, then {report.starts_run - report.core_starts} more)"
               if report.core_starts is not None and report.starts_run > report.core_starts else
               " (the default's schedule)" if report.core_starts is not None else "")
            + f" on a {report.coarse_intervals}-interval mesh, {report.converged} converged, "
            f"{report.distinct} distinct optima refined"
            + (f" ({len(report.optima) - report.distinct} refinements failed)" if len(report.optima) > report.distinct else "")
            + f", {report.time_s:.2f} s"
            + (" (budget spent: not every start ran)" if report.budget_exhausted else "")
            + ("; mirror-symmetric, so one class of each mirror pair was screened" if report.mirrored else "")
        )
        shown = min(4, len(report.optima))
        intervals = next((len(o.trajectory.state_poly.breaks) - 1 for o in report.optima if getattr(o, "trajectory", None) is not None), None)
        mesh = f"the search's {intervals}-interval mesh" if intervals else "the search's mesh"
        after = " (the plan's cost above: after its mesh refinement)" if refined else ""
        lines.append(f"  the best {shown} on {mesh}{after}:" if shown > 1 else f"  the best on {mesh}{after}:")
        for o in report.optima[:4]:
            twin = f" (its mirror image: class {o.mirror_class[0]:+d},{o.mirror_class[1]:+d})" if o.mirror_class is not None else ""
            lines.append(f"    cost {_g(o.cost, 8)}  T {_g(o.duration)} s  class {o.winding[0]:+d},{o.winding[1]:+d}{twin}  from '{o.start}'")
    elif report is not None and report.mode == "global":
        lines.append(f"  global search: {report.reason}")
    elif len(plan.starts) > 1:
        optima = plan.distinct_optima()
        lines.append(
            f"  local multi-start: {len(plan.starts)} guesses, {sum(s.status in ('optimal', 'acceptable') for s in plan.starts)} converged, "
            f"{len(optima)} distinct optima; best from '{plan.best_start}'"
            + (f" (costs on the {plan.refinement['meshes'][0]['intervals']}-interval mesh; the plan's above: after its mesh refinement)" if refined else "")
        )
        for s in optima[:4]:
            lines.append(f"    cost {_g(s.cost, 8)}  T {_g(s.duration)} s  from '{s.label}'")
    if audit:
        from .audit import UNITS

        worst = ", ".join(f"{k} {_g(v, 3)} {UNITS[k]}" for k, v in audit.violations.items())
        if audit.violations:  # an excess within its threshold (audit.thresholds: the solver's tolerance) is held
            worst = "worst excess over a limit between the nodes: " + worst + (
                " (each within its threshold: held)" if not audit.violated
                else "; over the threshold: " + ", ".join(f"{k} (threshold {_g(audit.thresholds[k], 3)} {UNITS[k]})" for k in audit.violated))
        else:
            worst = "no limits or obstacles to check between the nodes"
        verdict = "meets" if audit.accurate else "MISSES"
        lines.append(
            f"  audit: local error {_g(audit.local_error, 3)} rad {verdict} the tolerance {_g(audit.tolerance, 3)} rad; "
            f"open-loop replay error at goal {_g(audit.replay_error, 3)} rad; "
            f"{worst}"
        )
        if audit.contact is not None:
            lines.append(f"  smallest clearance from the obstacles: {audit.contact.describe()}")
        if refined:
            meshes = plan.refinement["meshes"]
            # a count repeated is the same count with its points moved (no new NLP)
            counts = " -> ".join(str(m["intervals"]) + (" (points moved)" if i and m["intervals"] == meshes[i - 1]["intervals"] else "")
                                 for i, m in enumerate(meshes))
            lines.append(f"  mesh refined: {counts} intervals in {plan.refinement['time_s']:.2f} s")
    for warning in plan.warnings:
        lines.append(f"  warning: {warning}")
    if folder is not None:
        lines.append(f"  wrote {folder}/")
    return "\n".join(lines)


def describe_tracking(results) -> str:
    """A comparison table of the controllers, each with its verdict (and engines:
    MuJoCo's rows are labelled ``[mujoco]``)."""
    width = max([44] + [len(r.label) for r in results])
    header = (
        f"  {'controller':<{width}} {'rms [mm]':>9} {'max [mm]':>9} {'final [mm]':>10} {'settle [s]':>10} {'effort':>9} "
        f"{'sat [s]':>7}  verdict"
    )
    lines = [header]
    for r in results:
        settle = "-" if r.settle_time_s is None else f"{r.settle_time_s:.3f}"
        verdict = "ok" if r.passed else f"FAILED: {r.failure}"
        lines.append(
            f"  {r.label:<{width}} {r.rms_error_m * 1e3:9.3g} {r.max_error_m * 1e3:9.3g} {r.final_error_m * 1e3:10.3g} "
            f"{settle:>10} {r.effort:9.4g} {r.saturated_time_s:7.3g}  {verdict}"
        )
    return "\n".join(lines)
