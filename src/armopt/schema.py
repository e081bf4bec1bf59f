"""The problem-file format as one table: every key, its type, unit, default and meaning.

``docs/problem-format.md`` (its key tables) and ``docs/problem.schema.json`` (for
editors) are generated from :data:`KEYS`; ``tests/test_newcomer.py`` checks that
both are up to date and that the loader (:mod:`armopt.problem`) accepts exactly
these keys, so a key added to the loader and not here fails the suite.

To add a key, add one :class:`Key` row below (its parent's row first), then run

    python -m armopt.schema --write

Paths are dotted; ``[]`` marks the items of a list (``obstacles[].radius``).
Keys of list items that depend on a discriminating key (a controller's
``kind``, later an obstacle's ``shape``) name the values they go with in
``only``; the discriminator is the item's choice key whose choices those are
(required or not: an optional ``shape`` with a default works the same way).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .problem import (  # the loader's kinds and bounds: the docs state what it enforces
    ACTUATIONS, COLLISIONS, CONTROLLER_KINDS, DYNAMICS, ELBOWS, ENGINES, FORMS, SEARCH_MODES, SOLVERS, LENGTH_RANGE, MASS_RANGE, MAX_ANGLE, MAX_BUDGET_S, MAX_DEGREE, MAX_DISTANCE, MAX_DURATION, MIN_DURATION,
    MAX_ENDPOINT_ANGLE, MAX_FORCE, MAX_GAIN, MAX_GRAVITY, MAX_INTERVALS, MAX_NOISE, MAX_PAYLOAD_INERTIA, MAX_RMS,
    MAX_SEED, MAX_SETTLE, MAX_SPEED, MAX_STARTS, MAX_TOLERANCE, MAX_TRACKED, MAX_WEIGHT, METHODS, RATE_RANGE, SHAPES,
    bound_text,
)

#: Value types and how the docs spell them.
TYPES = {
    "mapping": "mapping",
    "list": "list of mappings",
    "number": "number",
    "integer": "whole number",
    "boolean": "true / false",
    "boolean-or-auto": "true / false / `auto`",
    "string": "string",
    "choice": "one of",
    "pair": "list of 2 numbers",
    "pair-of-pairs": "list of 2 pairs [low, high]",
    "number-or-pair": "number, or list of 2 numbers",
    "number-or-mapping": "number, or mapping",
}


@dataclass(frozen=True)
class Key:
    """One key of a problem file.

    ``default``: ``None`` for a required key, else the text the docs show
    (``"-"`` for "absent: no such constraint"). ``example``: a value that
    the loader accepts for this key in the basic reach (with ``context``,
    dotted keys set or, with value ``None``, removed beside it).
    ``minimum``/``exclusive``/``maximum``: the fixed bounds the loader enforces,
    spelt with :mod:`armopt.problem`'s constants (``tests/test_newcomer.py`` checks
    them against the loader's errors for values far out of range).
    """

    path: str
    type: str
    unit: str = ""
    default: str | None = "-"
    description: str = ""
    example: Any = None
    choices: tuple = ()
    minimum: float | None = None
    exclusive: bool = False
    maximum: float | None = None
    only: tuple = ()
    context: tuple = ()  # ((dotted key, value or None), ...)

    @property
    def required(self) -> bool:
        return self.default is None

    @property
    def parent(self) -> str:
        return self.path.rsplit(".", 1)[0] if "." in self.path else ""

    @property
    def name(self) -> str:
        return self.path.rsplit(".", 1)[-1]


FEEDBACK = ("virtual-spring", "joint-pd")
FREE = {"free": True, "min": 0.3, "max": 4.0}
SEQUENCE = (("goal", None), ("duration", None))  # goals replace these

KEYS: tuple[Key, ...] = (
    Key("name", "string", default="the file's stem", example="my_reach",
        description="The problem's name; results go to `DIR/NAME/`. No `/` or `\\`."),
    # ------------------------------------------------------------------ arm
    Key("arm", "mapping", default=None, description="The arm: two uniform rods; q1, q2 are their absolute angles (docs/model.md)."),
    Key("arm.lengths", "pair", "m", None, "Link lengths l1, l2.", [1.0, 1.0], minimum=LENGTH_RANGE[0], maximum=LENGTH_RANGE[1]),
    Key("arm.masses", "pair", "kg", None, "Link masses m1, m2 (uniform rods).", [1.0, 1.0], minimum=MASS_RANGE[0], maximum=MASS_RANGE[1]),
    Key("arm.gravity", "number", "m/s^2", "9.81", "Gravity along -y; 0 for an arm moving in a horizontal plane.", 9.81,
        minimum=0, maximum=MAX_GRAVITY),
    Key("arm.actuation", "choice", "", "absolute",
        "Where the motors sit: `absolute` (both at the base, driving the links' absolute angles, e.g. by a belt) "
        "or `relative` (shoulder and elbow motors, the common serial arm). See docs/model.md, Actuation.", "relative",
        choices=ACTUATIONS),
    Key("arm.link_radius", "pair", "m", "[0, 0]", "Half-thickness r1, r2 of each link: the radius of its collision "
        "capsule (docs/collision.md).", [0.05, 0.04], minimum=0, maximum=MAX_DISTANCE),
    Key("arm.payload", "mapping", description="A load held at the tip, centred on it and turning with link 2; it "
        "enters the dynamics (docs/model.md, Payload)."),
    Key("arm.payload.mass", "number", "kg", "0", "The payload's mass.", 0.5, minimum=0, maximum=MASS_RANGE[1]),
    Key("arm.payload.inertia", "number", "kg m^2", "0", "The payload's moment of inertia about its own centre.",
        0.002, minimum=0, maximum=MAX_PAYLOAD_INERTIA),
    # ------------------------------------------------------------------ start and goal
    *(
        key
        for which, word in (("start", "Where the motion starts"), ("goal", "Where the motion ends"))
        for key in (
            Key(which, "mapping", default=None if which == "start" else "required unless `goals`",
                description=f"{word}: give exactly one of `xy` (a point) or `q` (angles)."
                + ("" if which == "start" else " Not with `goals`.")),
            Key(f"{which}.xy", "pair", "m", "-", "End-effector point (x, y), solved by inverse kinematics.", [0.8, 0.9]),
            Key(f"{which}.q", "pair", "rad", "-", "Absolute link angles (q1, q2) from the +x axis, anticlockwise; "
                "instead of `xy`.", [0.3, 1.2], context=((f"{which}.xy", None), (f"{which}.elbow", None)),
                minimum=-MAX_ENDPOINT_ANGLE, maximum=MAX_ENDPOINT_ANGLE),
            Key(f"{which}.elbow", "choice", "", "positive",
                "IK branch: `positive` puts the elbow angle q2 - q1 in [0, pi], `negative` in [-pi, 0], modulo 2 pi "
                "(the plan may end whole turns away, its winding class: the sign of sin(q2 - q1) holds). With `xy` only.",
                "negative", choices=ELBOWS),
            Key(f"{which}.velocity", "pair", "rad/s", "[0, 0]", "Absolute angular velocities (qd1, qd2).", [0.1, 0.0],
                minimum=-MAX_SPEED, maximum=MAX_SPEED),
            Key(f"{which}.hold", "boolean", "", "false", "At rest with zero acceleration here, so the torque is the "
                "holding torque G(q) there and a controller meets no torque step at rest; the ramp to it is steep "
                "unless `limits.torque_rate` bounds it (docs/accuracy.md). Needs zero velocity"
                + ("; not with radau." if which == "start" else "."), True),
        )
    ),
    # ------------------------------------------------------------------ duration
    Key("duration", "number-or-mapping", "s", "required unless `goals`",
        "A fixed duration (a number, at least 0.01 s), or a free one: `{free: true, min, max, guess}`. Not with `goals` "
        "(each goal gives its segment's).", 1.5, minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("duration.free", "boolean", "", None, "Must be `true`: the planner chooses the duration.", True,
        context=(("duration", FREE),)),
    Key("duration.min", "number", "s", "0.2", "Shortest duration allowed.", 0.3,
        context=(("duration", FREE),), minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("duration.max", "number", "s", "5.0", "Longest duration allowed.", 4.0,
        context=(("duration", FREE),), minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("duration.guess", "number", "s", "sqrt(min * max)", "Where the search for the duration starts.", 1.0,
        minimum=MIN_DURATION, maximum=MAX_DURATION, context=(("duration", FREE),)),
    # ------------------------------------------------------------------ cost
    Key("cost", "mapping", description="The objective: `effort` * integral of tau^T tau dt + `time` * duration."),
    Key("cost.effort", "number", "1/(N^2 m^2 s)", "1.0", "Weight of the torque integral (motor torques).", 2.0,
        minimum=0, maximum=MAX_WEIGHT),
    Key("cost.time", "number", "1/s", "0.0", "Weight of the duration; needs a free duration. Without it the duration is chosen "
        "by effort alone, which often falls as a motion slows (without gravity always): the plan may run to "
        "`duration.max`.", 5.0,
        context=(("duration", FREE),), minimum=0, maximum=MAX_WEIGHT),
    # ------------------------------------------------------------------ limits
    Key("limits", "mapping", description="Bounds held at the nodes and checked between them by the audit."),
    Key("limits.torque", "pair", "N m", "-", "|tau_i| <= limit, motor torques.", [40.0, 40.0], minimum=0,
        exclusive=True),
    Key("limits.velocity", "pair", "rad/s", "-", "|qd_i| <= limit, absolute angular velocities.", [8.0, 8.0],
        minimum=0, exclusive=True),
    Key("limits.elbow", "pair", "rad", "-", "Lower and upper bound on the elbow angle q2 - q1.", [0.1, 3.0]),
    Key("limits.angles", "pair-of-pairs", "rad", "-", "Joint ranges `[[q1min, q1max], [q2min, q2max]]` on the "
        "absolute angles, held densely; the start must lie inside, and the global search keeps only the winding "
        "classes whose goal angles do (docs/limits.md, Joint ranges).", [[-3.2, 3.2], [-3.2, 3.2]], minimum=-MAX_ANGLE, maximum=MAX_ANGLE),
    Key("limits.torque_rate", "pair", "N m/s", "-", "|d tau_i / dt| <= limit, motor torques, held densely (with radau, degree >= 2: "
        "its torque is then made continuous at the nodes); docs/limits.md, Joint ranges and torque rates.", [200.0, 200.0], minimum=0,
        exclusive=True),
    # ------------------------------------------------------------------ via points and goal sequences
    Key("via", "list", default="[]", description="Points the end effector passes, in order (docs/phases.md): each "
        "at a given time or at one the planner chooses. Not with `goals`.", example=[{"xy": [1.0, 0.9], "time": 0.5}]),
    Key("via[].xy", "pair", "m", None, "The point (x, y); it must be reachable.", [1.0, 0.9]),
    Key("via[].time", "number", "s", "the planner's choice", "When it is passed, from the start: inside the "
        "duration (for a free duration, below its max), after the via points before it, each gap at least 0.01 s.", 0.5, minimum=MIN_DURATION),
    Key("via[].elbow", "choice", "", "either", "The elbow branch there, the sign of sin(q2 - q1).", "negative",
        choices=ELBOWS),
    Key("via[].velocity", "pair", "m/s", "any", "The end-effector velocity (vx, vy) there.", [-1.0, 0.0],
        minimum=-MAX_SPEED, maximum=MAX_SPEED),
    Key("goals", "list", default="-", description="Instead of `goal` and `duration`: a sequence of goals planned "
        "as one motion (a pick-and-place cycle, docs/phases.md). Each is reached at rest at the end of its "
        "segment; the last one is the plan's goal.",
        example=[{"xy": [0.8, 0.9], "duration": 1.0}, {"xy": [1.2, -0.6], "duration": 1.0}],
        context=SEQUENCE),
    Key("goals[].xy", "pair", "m", None, "The goal point (x, y), solved by inverse kinematics.", [0.8, 0.9],
        context=SEQUENCE),
    Key("goals[].elbow", "choice", "", "positive", "IK branch, as `goal.elbow`: the sign of sin(q2 - q1).", "negative", choices=ELBOWS,
        context=SEQUENCE),
    Key("goals[].hold", "boolean", "", "false (true with a dwell)", "Arrive with zero acceleration: the torque is the "
        "holding torque G(q) on both sides; the ramp to it is steep unless `limits.torque_rate` bounds it (docs/accuracy.md).", True, context=SEQUENCE),
    Key("goals[].dwell", "number", "s", "0", "How long the arm rests at the goal before the next segment; a dwell "
        "implies `hold`.", 0.3, context=SEQUENCE, minimum=0, maximum=MAX_DURATION),
    Key("goals[].duration", "number-or-mapping", "s", None, "The duration of the segment that ends at this goal: "
        "fixed (a number, at least 0.01 s) or free, `{free: true, min, max, guess}`.", FREE,
        context=SEQUENCE, minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("goals[].duration.free", "boolean", "", None, "Must be `true`: the planner chooses the segment's duration.",
        True, context=SEQUENCE),
    Key("goals[].duration.min", "number", "s", "0.2", "Shortest segment.", 0.3,
        context=SEQUENCE, minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("goals[].duration.max", "number", "s", "5.0", "Longest segment.", 4.0,
        context=SEQUENCE, minimum=MIN_DURATION, maximum=MAX_DURATION),
    Key("goals[].duration.guess", "number", "s", "sqrt(min * max)", "Where the search for the segment's duration "
        "starts.", 1.0, minimum=MIN_DURATION, maximum=MAX_DURATION, context=SEQUENCE),
    # ------------------------------------------------------------------ obstacles
    Key("obstacles", "list", default="[]", description="Convex keep-out shapes for the links (or the tip, "
        "see `collision`); docs/collision.md.", example=[{"center": [0.1, 0.5], "radius": 0.1}]),
    Key("obstacles[].shape", "choice", "", "circle", "The shape: a circle, a rectangle, or a half-plane.", "circle",
        choices=SHAPES, only=SHAPES),
    Key("obstacles[].center", "pair", "m", None, "Centre (x, y).", [0.1, 0.5], only=("circle", "box"),
        minimum=-MAX_DISTANCE, maximum=MAX_DISTANCE),
    Key("obstacles[].radius", "number", "m", None, "Radius.", 0.1, only=("circle",), minimum=0, exclusive=True, maximum=MAX_DISTANCE),
    Key("obstacles[].size", "pair", "m", None, "Width and height (w, h) before turning.", [0.1, 0.1], only=("box",),
        minimum=0, exclusive=True, maximum=MAX_DISTANCE),
    Key("obstacles[].angle", "number", "rad", "0", "Turn of the rectangle, anticlockwise.", 0.3, only=("box",),
        minimum=-MAX_ANGLE, maximum=MAX_ANGLE),
    Key("obstacles[].point", "pair", "m", None, "A point (x, y) on the wall's line.", [0.0, -1.2], only=("wall",),
        minimum=-MAX_DISTANCE, maximum=MAX_DISTANCE),
    Key("obstacles[].normal", "pair", "", None, "The line's normal, pointing into the free side (any length but "
        "0).", [0.0, 1.0], only=("wall",), minimum=-MAX_DISTANCE, maximum=MAX_DISTANCE),
    Key("collision", "choice", "", "arm", "Which bodies keep out of the obstacles: `arm`, both link capsules; "
        "`end-effector`, the tip point only.", "end-effector", choices=COLLISIONS),
    # ------------------------------------------------------------------ transcription
    Key("transcription", "mapping", description="How the problem becomes a nonlinear program (docs/transcription.md)."),
    Key("transcription.method", "choice", "", "hermite-simpson", "Collocation scheme.", "trapezoidal", choices=METHODS),
    Key("transcription.intervals", "integer", "", "50", "Mesh intervals N (N + 1 nodes).", 40, minimum=1, maximum=MAX_INTERVALS),
    Key("transcription.degree", "integer", "", "3 (radau)", "Collocation points per interval, with `method: radau` "
        "only.", 4, context=(("transcription.method", "radau"),), minimum=1, maximum=MAX_DEGREE),
    Key("transcription.solver", "choice", "", "auto", "NLP solver of the plan; `auto` takes fatrop for a local "
        "multi-start or a batch up to N = 100 with a fixed duration, IPOPT otherwise (a one-off solve, and the global "
        "search's solves on the problem's mesh). The global search screens its starts on fatrop (IPOPT with obstacles).", "ipopt", choices=SOLVERS),
    Key("transcription.dynamics", "choice", "", "explicit", "`explicit`: the accelerations substituted by forward "
        "dynamics, qdd = M^-1 (S tau - c - G); `implicit`: the accelerations are variables.", "implicit",
        choices=DYNAMICS),
    Key("transcription.form", "choice", "", "auto", "With `method: hermite-simpson` only: how it holds each midpoint state: `compressed`: "
        "the Hermite cubic's midpoint, an expression of the interval's ends (fewer variables and rows, a denser "
        "Hessian: compiled, a solve of the basic reach about 20% faster; interpreted, 1.3x slower); `separated`: a "
        "variable held to it by a row. The same NLP, the same optima; from a given guess the solver may end in "
        "another of them. `auto`: compressed for a local solve with compiled functions (`jit`, not expanded), separated "
        "otherwise and for the global search and via points and goal sequences, whose starts were tuned on it "
        "(docs/transcription.md).", "separated", choices=FORMS,
        context=(("transcription.method", "hermite-simpson"),)),
    Key("transcription.jit", "boolean-or-auto", "", "auto", "Compile the NLP's derivatives to C with `$CC` (default "
        "gcc), solves about 20% faster: once per machine, 0.2 to 0.3 s for each kind of stage, kept in the cache folder (`$ARMOPT_CACHE_DIR`, "
        "else `$XDG_CACHE_HOME/armopt`, else `~/.cache/armopt`; `off` turns it off). `auto`: where there is a compiler and a cache folder it can write; "
        "`true`: always (an error without a compiler; also `--jit`); `false`: never.", False),
    Key("transcription.tolerance", "number", "rad", "1e-5", "Local state error allowed per interval: the plan's "
        "own torques integrated over each interval against its polynomial (docs/accuracy.md). The mesh is refined "
        "until every interval meets it; a plan that does not is `inaccurate` (exit 1).", 1e-6,
        minimum=0, exclusive=True, maximum=MAX_TOLERANCE),
    Key("transcription.refine", "boolean", "", "true", "Refine the mesh to meet the tolerance; `false` keeps "
        "`intervals` uniform (the verdict still applies).", False),
    Key("transcription.max_intervals", "integer", "", "max(400, intervals)", "The cap on refinement's intervals "
        "(>= `intervals`).", 100, minimum=1, maximum=MAX_INTERVALS),
    # ------------------------------------------------------------------ tracking
    Key("tracking", "mapping", description="How `armopt track` replays the plan in closed loop."),
    Key("tracking.rate_hz", "number", "Hz", "1000", "Control loop rate; torques are held between ticks.", 500,
        minimum=RATE_RANGE[0], maximum=RATE_RANGE[1]),
    Key("tracking.engine", "choice", "", "builtin", "The simulator that steps the plant: armopt's own, or MuJoCo "
        "(`pip install 'armopt[mujoco]'`).", "builtin", choices=ENGINES),
    Key("tracking.controllers", "list", default="the three defaults",
        description="Controllers to compare, each a mapping with `kind`. Default: virtual-spring K=400 D=40, "
        "joint-pd Kp=200 Kd=20 and computed-torque Kp=100 Kd=20, with their default flags.",
        example=[{"kind": "joint-pd", "kp": [200, 200], "kd": 20}]),
    Key("tracking.controllers[].kind", "choice", "", None, "The controller (docs/model.md).", "computed-torque",
        choices=CONTROLLER_KINDS),
    Key("tracking.controllers[].stiffness", "number-or-pair", "N/m", "400", "Cartesian spring stiffness per axis.",
        1600, only=("virtual-spring",), minimum=0, maximum=MAX_GAIN),
    Key("tracking.controllers[].damping", "number-or-pair", "N s/m", "40", "Cartesian damping per axis.", [80, 80], only=("virtual-spring",),
        minimum=0, maximum=MAX_GAIN),
    Key("tracking.controllers[].kp", "number-or-pair", "N m/rad | 1/s^2", "200 | 100",
        "Proportional gain per joint: [N m/rad] for joint-pd (default 200), [1/s^2] for computed-torque "
        "(default 100).", [200, 200], only=("joint-pd", "computed-torque"), minimum=0, maximum=MAX_GAIN),
    Key("tracking.controllers[].kd", "number-or-pair", "N m s/rad | 1/s", "20",
        "Derivative gain per joint: [N m s/rad] for joint-pd, [1/s] for computed-torque.", 20,
        only=("joint-pd", "computed-torque"), minimum=0, maximum=MAX_GAIN),
    Key("tracking.controllers[].feedforward", "boolean", "", "true", "Add the plan's torques.", False,
        only=FEEDBACK),
    Key("tracking.controllers[].gravity_compensation", "boolean", "", "true (spring) | false (pd)",
        "Add the model's gravity torques at the measured angles.", True, only=FEEDBACK),
    Key("tracking.plant", "mapping", description="Model mismatch: the simulated arm's values that differ from `arm`."),
    Key("tracking.plant.lengths", "pair", "m", "arm.lengths", "The plant's link lengths.", [1.0, 1.05],
        minimum=LENGTH_RANGE[0], maximum=LENGTH_RANGE[1]),
    Key("tracking.plant.masses", "pair", "kg", "arm.masses", "The plant's masses.", [1.3, 1.3],
        minimum=MASS_RANGE[0], maximum=MASS_RANGE[1]),
    Key("tracking.plant.gravity", "number", "m/s^2", "arm.gravity", "The plant's gravity.", 9.5, minimum=0, maximum=MAX_GRAVITY),
    Key("tracking.plant.payload", "mapping", default="arm.payload", description="The plant's payload, whole: an "
        "unplanned or wrong load (what it omits is 0)."),
    Key("tracking.plant.payload.mass", "number", "kg", "0", "The plant's payload mass.", 0.5, minimum=0, maximum=MASS_RANGE[1]),
    Key("tracking.plant.payload.inertia", "number", "kg m^2", "0", "The plant's payload inertia about its centre.",
        0.002, minimum=0, maximum=MAX_PAYLOAD_INERTIA),
    Key("tracking.disturbance", "mapping", description="An end-effector force pulse."),
    Key("tracking.disturbance.force", "pair", "N", None, "Force (Fx, Fy) during the pulse.", [5.0, 0.0],
        minimum=-MAX_FORCE, maximum=MAX_FORCE),
    Key("tracking.disturbance.start", "number", "s", None, "When the pulse starts: before the replay ends (the duration, a free window's longest, plus `tracking.settle`), else an error.", 0.4, minimum=0, maximum=MAX_TRACKED),
    Key("tracking.disturbance.duration", "number", "s", None, "How long it lasts.", 0.05, minimum=0, exclusive=True, maximum=MAX_TRACKED),
    Key("tracking.settle", "number", "s", "0.5", "Time simulated after the plan ends, holding the goal.", 1.0,
        minimum=0, maximum=MAX_SETTLE),
    Key("tracking.noise", "number", "rad", "0", "Standard deviation of the angle measurement noise; the measured velocities get noise x rate_hz / 10 [rad/s].", 0.001,
        minimum=0, maximum=MAX_NOISE),
    Key("tracking.seed", "integer", "", "0", "Seed of the noise.", 3, minimum=0, maximum=MAX_SEED),
    Key("tracking.max_rms_m", "number", "m", "0.005", "A controller whose RMS end-effector error exceeds this "
        "fails, as does one whose loop diverges: `track` and `batch --track` exit 1.", 0.01, minimum=0, exclusive=True, maximum=MAX_RMS),
    # ------------------------------------------------------------------ search
    Key("search", "mapping", description="How hard to look for the best local optimum: docs/search.md."),
    Key("search.mode", "choice", "", "global", "`global`: screen starts across winding classes, swing shapes and "
        "durations on a coarse mesh, hop around the best, refine the best few on the problem's mesh (a plain reach "
        "with nothing to search gets one local solve); `local`: one guess in the base class, or with a free duration or obstacles "
        "6 (durations of the window, one turn of both joints the other way, obstacle bumps), more with `starts`. "
        "Also `--global` / `--local`. With `via` or `goals` always local (docs/phases.md).", "local",
        choices=SEARCH_MODES),
    Key("search.starts", "integer", "", "the search's own count", "Starts actually run, hops included (with `mode: "
        "local`, the guesses tried; it begins none after 120 s, and the plan's warnings say how many it left out). A count of at least the count a default search reports adds to the default's starts instead of cutting them: docs/search.md. Also `--starts`.", 8, minimum=1, maximum=MAX_STARTS),
    Key("search.seed", "integer", "", "0", "Seed of the random starts. Also `--seed`.", 2, minimum=0, maximum=MAX_SEED),
    Key("search.budget_s", "number", "s", "30", "Wall-time budget of the screen; starts not begun by then do not run, "
        "and the report says so. The polish and the mesh refinement of its best optima come after it, so a search "
        "can take longer.", 10.0, minimum=0, exclusive=True, maximum=MAX_BUDGET_S),
)

BY_PATH = {key.path: key for key in KEYS}


def children(parent: str, only: str | None = None) -> list[Key]:
    """The keys directly under ``parent`` (``""``: the top level; ``"obstacles[]"``: an
    item of the list). With ``only``, the keys of an item of that kind."""
    return [
        k for k in KEYS
        if k.parent == parent and (only is None or not k.only or only in k.only)
    ]


def discriminator(item: str) -> Key | None:
    """The choice key of a list item (``"tracking.controllers[]"``) whose values the
    other keys' ``only`` name (a controller's ``kind``), or None."""
    keys = children(item)
    named = {kind for k in keys for kind in k.only}
    return next((k for k in keys if k.type == "choice" and named and named <= set(k.choices)), None)


def mappings() -> list[tuple[str, str | None]]:
    """Every mapping of the format, as (parent path, kind of item or None)."""
    out = [("", None)]
    for key in KEYS:
        if key.type in ("mapping", "number-or-mapping"):
            out.append((key.path, None))
        elif key.type == "list":
            chooser = discriminator(key.path + "[]")
            if chooser is not None:
                out.extend((key.path + "[]", kind) for kind in chooser.choices)
            else:
                out.append((key.path + "[]", None))
    return out


# ---------------------------------------------------------------------- the docs' tables
BEGIN = "<!-- keys: generated from src/armopt/schema.py by `python -m armopt.schema --write`; edit there -->"
END = "<!-- end of generated keys -->"


def _value(value) -> str:
    return json.dumps(value).replace('"', "") if not isinstance(value, str) else value


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _type_text(key: Key) -> str:
    text = TYPES[key.type]
    if key.choices:
        text += " " + ", ".join(f"`{c}`" for c in key.choices)
    bound = []
    integer = key.type == "integer"
    if key.minimum is not None:
        bound.append(f"{'>' if key.exclusive else '>='} {bound_text(key.minimum, integer)}")
    if key.maximum is not None:
        bound.append(f"<= {bound_text(key.maximum, integer)}")
    if bound:
        text += " (" + ", ".join(bound) + (" each" if "pair" in key.type else "") + ")"
    return text


def markdown_tables() -> str:
    """The key tables of docs/problem-format.md, one per section."""
    sections: dict[str, list[Key]] = {}
    for key in KEYS:
        top = key.path.split(".")[0].split("[")[0]
        sections.setdefault(top, []).append(key)
    lines = [BEGIN, ""]
    for top, keys in sections.items():
        lines += [f"### `{top}`", "", "| key | type | unit | default | meaning | example |", "|---|---|---|---|---|---|"]
        for key in keys:
            default = "**required**" if key.required else _cell(key.default)
            description = key.description + (f" (kind: {', '.join(key.only)})" if key.only else "")
            example = "" if key.example is None else f"`{_cell(_value(key.example))}`"
            lines.append(
                f"| `{key.path}` | {_cell(_type_text(key))} | {_cell(key.unit)} | {default} | {_cell(description)} | {example} |"
            )
        lines.append("")
    lines.append(END)
    return "\n".join(lines)


def update_markdown(text: str) -> str:
    """``text`` with its generated region replaced by :func:`markdown_tables`."""
    head, _, rest = text.partition(BEGIN)
    _, found, tail = rest.partition(END)
    if not found:
        raise ValueError("docs/problem-format.md has lost its generated-region markers")
    return head + markdown_tables() + tail


# ---------------------------------------------------------------------- JSON Schema
def _leaf(key: Key) -> dict:
    bound = {}
    if key.minimum is not None:
        bound["exclusiveMinimum" if key.exclusive else "minimum"] = key.minimum
    if key.maximum is not None:
        bound["maximum"] = key.maximum
    number = {"type": "number", **bound}
    pair = {"type": "array", "items": number, "minItems": 2, "maxItems": 2}
    schema = {
        "number": number,
        "integer": {"type": "integer", **bound},
        "boolean": {"type": "boolean"},
        "boolean-or-auto": {"oneOf": [{"type": "boolean"}, {"enum": ["auto"]}]},
        "string": {"type": "string", "minLength": 1},
        "choice": {"enum": list(key.choices)},
        "pair": pair,
        "pair-of-pairs": {"type": "array", "items": pair, "minItems": 2, "maxItems": 2},
        "number-or-pair": {"oneOf": [number, pair]},
    }[key.type]
    return {"description": _plain(key), **schema}


def _plain(key: Key) -> str:
    unit = f" [{key.unit}]" if key.unit else ""
    default = "" if key.required or key.default == "-" else f" Default: {key.default}."
    return f"{key.description.replace('`', '')}{unit}{default}"


def _object(parent: str, only: str | None = None) -> dict:
    properties, required = {}, []
    for key in children(parent, only):
        if key.type == "mapping":
            node = _object(key.path)
        elif key.type == "list":
            node = _list(key.path)
        elif key.type == "number-or-mapping":
            node = {"oneOf": [_leaf(Key(key.path, "number",
            minimum=key.minimum, exclusive=key.exclusive, maximum=key.maximum)), _object(key.path)]}
        else:
            node = _leaf(key)
        if only is not None and key is discriminator(parent):
            node = {"description": _plain(key), "const": only}
        node.setdefault("description", _plain(key))
        properties[key.name] = node
        if key.required:
            required.append(key.name)
    out = {"type": "object", "properties": properties, "additionalProperties": False}
    if required:
        out["required"] = required
    if {"xy", "q"} <= set(properties):
        out["oneOf"] = [{"required": ["xy"]}, {"required": ["q"]}]
    if {"goal", "goals"} <= set(properties):
        out["oneOf"] = [{"required": ["goal", "duration"]}, {"required": ["goals"]}]
    return out


def _list(path: str) -> dict:
    item = path + "[]"
    kinds = [kind for parent, kind in mappings() if parent == item and kind is not None]
    items = {"anyOf": [_object(item, kind) for kind in kinds]} if kinds else _object(item)
    return {"type": "array", "items": items}


def json_schema() -> dict:
    """A JSON Schema (draft 2020-12) of the problem file, for editors' YAML support."""
    out = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "armopt problem file",
        "description": "A planar two-link arm motion-planning problem; see docs/problem-format.md.",
    }
    out.update(_object(""))
    return out


def json_text() -> str:
    return json.dumps(json_schema(), indent=2) + "\n"


# ---------------------------------------------------------------------- command
DOCS = Path(__file__).resolve().parents[2] / "docs"


def write(docs: Path = DOCS) -> list[Path]:
    """Regenerate the docs' key tables and the JSON Schema in ``docs``."""
    markdown = docs / "problem-format.md"
    markdown.write_text(update_markdown(markdown.read_text()))
    schema = docs / "problem.schema.json"
    schema.write_text(json_text())
    return [markdown, schema]


if __name__ == "__main__":
    if "--write" in sys.argv[1:]:
        for path in write():
            print(f"wrote {path}")
    else:
        print(markdown_tables())


# ---------------------------------------------------------------------- `armopt init`
TEMPLATE = """\
# {name}: a problem file for armopt (every key: docs/problem-format.md).
# Check it with `armopt check {file}`, solve it with `armopt solve {file} --out out --report`.
# Units: m, kg, s, rad, N, N m. Angles are absolute: from the +x axis, anticlockwise.
name: {name}
arm:
  lengths: [1.0, 1.0]      # l1, l2 [m]
  masses: [1.0, 1.0]       # m1, m2 [kg], uniform rods
  gravity: 9.81            # [m/s^2] along -y; 0 for a horizontal arm
  actuation: absolute      # absolute (motors at the base) | relative (shoulder and elbow motors)
  # link_radius: [0.0, 0.0]  # half-thickness of each link [m]: its collision capsule
  # payload: {{mass: 0.5, inertia: 0.0}}  # a load at the tip [kg], [kg m^2 about its centre]
start:
  xy: [1.2, -0.6]          # end-effector point [m], solved by inverse kinematics ...
  elbow: positive          # positive | negative: the sign of sin(q2 - q1), the IK branch
  # q: [-1.3, 0.37]        # ... or the absolute link angles [rad] instead of xy and elbow
  # velocity: [0.0, 0.0]   # [rad/s]; default: at rest
goal:
  xy: [-0.4, 1.3]
  elbow: positive
duration: 1.0              # [s]; or free in a window: {{free: true, min: 0.3, max: 4.0}}, priced by cost.time
# via:                     # points passed on the way, in order (docs/phases.md)
#   - {{xy: [1.3, 0.7], time: 0.4}}            # [m], at a given time [s] ...
#   - {{xy: [0.5, 1.5]}}                       # ... or at one the planner chooses
# goals: instead of goal and duration, a sequence: [{{xy: [1.3, 0.6], duration: 0.8, dwell: 0.3}}, ...]
cost:
  effort: 1.0              # weight of the integral of tau^T tau [N^2 m^2 s]
  # time: 0.0              # weight of the duration [1/s]; needs a free duration
limits:                    # each optional; held at the nodes, checked between them
  torque: [40.0, 40.0]     # |tau_i| <= [N m]
  # velocity: [8.0, 8.0]   # |qd_i| <= [rad/s]
  # elbow: [0.1, 3.0]      # bounds on q2 - q1 [rad]
  # angles: [[-3.2, 3.2], [-3.2, 3.2]]   # joint ranges [[q1min, q1max], [q2min, q2max]] [rad]
  # torque_rate: [200, 200]   # |d tau_i / dt| <= [N m/s]
# obstacles:               # convex keep-out shapes for both links (docs/collision.md)
#   - {{center: [0.1, 0.5], radius: 0.1}}                      # circle [m]
#   - {{shape: box, center: [1.6, 0.6], size: [0.3, 0.2], angle: 0.0}}   # rectangle [m], [rad]
#   - {{shape: wall, point: [0.0, -1.2], normal: [0.0, 1.0]}}  # half-plane; the normal points to the free side
# collision: arm           # arm (both link capsules) | end-effector (the tip only)
transcription:
  method: hermite-simpson  # trapezoidal | hermite-simpson | radau
  intervals: 50            # mesh intervals N
# search:                  # how hard to look for the best local optimum
#   mode: global           # global (default) | local
#   budget_s: 30           # the screen's wall-time budget [s]; the refinement comes after it
tracking:                  # used by `armopt track`
  rate_hz: 1000            # control loop rate [Hz]
  # engine: builtin        # builtin | mujoco (pip install 'armopt[mujoco]')
  controllers:
    - {{kind: virtual-spring, stiffness: 400, damping: 40, feedforward: true, gravity_compensation: true}}
    - {{kind: joint-pd, kp: [200, 200], kd: [20, 20], feedforward: true}}
    - {{kind: computed-torque, kp: 100, kd: 20}}
  # plant: {{masses: [1.3, 1.3], payload: {{mass: 0.5}}}}        # model mismatch [kg]: heavier, an unplanned load
  # disturbance: {{force: [5.0, 0.0], start: 0.4, duration: 0.05}}   # [N], [s], [s]
"""


def template(name: str, file: str | None = None) -> str:
    """The commented problem file that ``armopt init NAME`` writes."""
    return TEMPLATE.format(name=name, file=file or f"{name}.yaml")
