"""Problem files: the YAML format of docs/interface and a strict loader.

:func:`load_problem` reads a file into a frozen :class:`Problem`. Every error
is an :class:`armopt.ProblemError` with one line naming the file and the key
path, e.g. ``problems/x.yaml: goal.xy: point (3, 0) is outside the reachable
annulus 0 <= r <= 2 (r = 3)``. Nothing is silently defaulted over what the user
wrote; absent optional keys take the documented defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .arm import ELBOWS, Arm
from .dynamics import ACTUATIONS
from .errors import ProblemError, UnreachableError
from .transcription import METHODS

SOLVERS = ("auto", "ipopt", "fatrop")
DYNAMICS = ("implicit", "explicit")
CONTROLLER_KINDS = ("virtual-spring", "joint-pd", "computed-torque")
ENGINES = ("builtin", "mujoco")  # tracking.engine; mujoco is an optional extra


@dataclass(frozen=True)
class Endpoint:
    """A start or goal: absolute angles ``q`` [rad] and velocities [rad/s].

    ``xy`` and ``elbow`` record the Cartesian point it came from, if any.
    """

    q: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    xy: tuple[float, float] | None = None
    elbow: str | None = None
    #: at rest with zero acceleration here, so the torque is the holding torque G(q)
    hold: bool = False

    @property
    def state(self) -> np.ndarray:
        """shape (4,), order [q1, q2, qd1, qd2]"""
        return np.array([*self.q, *self.velocity])


@dataclass(frozen=True)
class Duration:
    """Fixed (``free=False``: ``value``) or free within [``min``, ``max``], guessed at ``guess`` [s]."""

    free: bool
    value: float | None = None
    min: float | None = None
    max: float | None = None
    guess: float | None = None


@dataclass(frozen=True)
class Cost:
    effort: float = 1.0  # weight of the integral of tau^T tau
    time: float = 0.0  # weight of the duration [per s]


@dataclass(frozen=True)
class Limits:
    torque: tuple[float, float] | None = None  # |tau_i| <= [N m]
    velocity: tuple[float, float] | None = None  # |qd_i| <= [rad/s]
    elbow: tuple[float, float] | None = None  # bounds on q2 - q1 [rad]


@dataclass(frozen=True)
class Obstacle:
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Transcription:
    method: str = "hermite-simpson"
    intervals: int = 50
    degree: int | None = None  # radau only; default 3
    solver: str = "auto"  # auto | ipopt | fatrop (see armopt.planner.choose_solver)
    dynamics: str = "explicit"  # explicit (qdd = M^-1 (S tau - c - G) substituted; the default) | implicit
    jit: bool = False  # compile the NLP's functions to C (needs a C compiler; see armopt.nlp)
    tolerance: float = 1e-5  # local state error per interval [rad] (docs/accuracy.md)
    refine: bool = True  # refine the mesh until every interval meets the tolerance
    max_intervals: int | None = None  # the cap on refinement; None: max(400, intervals)
    #: each interval's fraction of the duration (set by refinement; None: uniform)
    mesh: tuple | None = None

    @property
    def interval_cap(self) -> int:
        return self.max_intervals if self.max_intervals is not None else max(400, self.intervals)


@dataclass(frozen=True)
class Search:
    """How hard to look for the best local optimum (see armopt.search).

    ``mode``: ``global`` (the default: screen many starts, refine the best) or
    ``local`` (the nearest class's few guesses only); ``starts``: starts actually
    run (default: the search's own count); ``seed`` for the random starts;
    ``budget_s``: wall-time budget of the search [s] (default 30).
    """

    mode: str = "global"
    starts: int | None = None
    seed: int = 0
    budget_s: float | None = None


@dataclass(frozen=True)
class Controller:
    kind: str
    gains: tuple = ()  # (name, value) pairs, values are floats or float pairs

    def get(self, name, default=None):
        return dict(self.gains).get(name, default)


@dataclass(frozen=True)
class Disturbance:
    force: tuple[float, float]
    start: float
    duration: float


@dataclass(frozen=True)
class Tracking:
    rate_hz: float = 1000.0
    controllers: tuple[Controller, ...] = ()
    plant: tuple = ()  # (field, value) pairs that differ from the planned arm
    disturbance: Disturbance | None = None
    settle: float = 0.5  # [s] simulated past the plan's end
    noise: float = 0.0  # std of angle measurement noise [rad]
    seed: int = 0
    engine: str = "builtin"  # the simulator that steps the plant: builtin | mujoco
    max_rms_m: float = 0.005  # a controller whose RMS end-effector error exceeds this [m] fails


@dataclass(frozen=True)
class Problem:
    name: str
    arm: Arm
    start: Endpoint
    goal: Endpoint
    duration: Duration
    cost: Cost = field(default_factory=Cost)
    limits: Limits = field(default_factory=Limits)
    obstacles: tuple[Obstacle, ...] = ()
    transcription: Transcription = field(default_factory=Transcription)
    tracking: Tracking | None = None
    source: str | None = None
    search: Search = field(default_factory=Search)

    def with_changes(self, **changes) -> "Problem":
        return replace(self, **changes)

    def with_jit(self) -> "Problem":
        """The same problem with ``transcription.jit`` on."""
        return replace(self, transcription=replace(self.transcription, jit=True))


# ---------------------------------------------------------------------- parsing helpers
class _Reader:
    """Reads one mapping, remembering the key path for error messages."""

    def __init__(self, source: str, path: str, data: Any):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            self.fail(f"expected a mapping, got {_kind(data)}")
        self.data = data
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, message: str, key: str | None = None):
        where = key if key is not None else (self.path or "(top level)")
        raise ProblemError(f"{self.source}: {where}: {message}")

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, required: bool = False):
        if name not in self.data:
            if required:
                self.fail("missing required key", self.key(name))
            return None
        self.used.add(name)
        return self.data[name]

    def sub(self, name: str, required: bool = False) -> "_Reader | None":
        value = self.raw(name, required)
        if value is None and not required and name not in self.data:
            return None
        return _Reader(self.source, self.key(name), value)

    def number(self, name, required=False, default=None, minimum=None, maximum=None, strict_min=False, integer=False):
        value = self.raw(name, required)
        if value is None:
            if name in self.data:
                self.fail("expected a number, got null", self.key(name))
            return default
        return _number(self, self.key(name), value, minimum, maximum, strict_min, integer)

    def pair(self, name, required=False, positive=False, minimum=None):
        value = self.raw(name, required)
        if value is None:
            if name in self.data:
                self.fail("expected a list of 2 numbers, got null", self.key(name))
            return None
        return _pair(self, self.key(name), value, positive, minimum)

    def choice(self, name, options, default=None, required=False):
        value = self.raw(name, required)
        if value is None:
            if name in self.data:
                self.fail(f"expected one of {', '.join(options)}, got null", self.key(name))
            return default
        if not isinstance(value, str) or value not in options:
            self.fail(f"expected one of {', '.join(options)}, got {value!r}", self.key(name))
        return value

    def boolean(self, name, default):
        value = self.raw(name)
        if value is None:
            return default
        if not isinstance(value, bool):
            self.fail(f"expected true or false, got {value!r}", self.key(name))
        return value

    def done(self):
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            key = unknown[0]
            self.fail(f"unknown key (expected one of: {', '.join(sorted(self.known))})", self.key(str(key)))

    known: tuple = ()


def _kind(value) -> str:
    if value is None:
        return "null"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(type(value), type(value).__name__)


def _number(reader, key, value, minimum=None, maximum=None, strict_min=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        reader.fail(f"expected a number, got {_kind(value)} {value!r}" if isinstance(value, str) else f"expected a number, got {_kind(value)}", key)
    if integer and (not isinstance(value, int) and not float(value).is_integer()):
        reader.fail(f"expected a whole number, got {value}", key)
    value = float(value)
    if not math.isfinite(value):
        reader.fail(f"expected a finite number, got {value}", key)
    if minimum is not None and (value <= minimum if strict_min else value < minimum):
        reader.fail(f"must be {'>' if strict_min else '>='} {minimum:g}, got {value:g}", key)
    if maximum is not None and value > maximum:
        reader.fail(f"must be <= {maximum:g}, got {value:g}", key)
    return int(value) if integer else value


def _pair(reader, key, value, positive=False, minimum=None):
    if not isinstance(value, (list, tuple)):
        reader.fail(f"expected a list of 2 numbers, got {_kind(value)}", key)
    if len(value) != 2:
        reader.fail(f"expected a list of 2 numbers, got {len(value)}", key)
    numbers = tuple(
        _number(reader, f"{key}[{i}]", v, minimum=0.0 if positive else minimum, strict_min=positive)
        for i, v in enumerate(value)
    )
    return numbers


def _reader(source, path, data, known):
    reader = _Reader(source, path, data)
    reader.known = known
    return reader


# ---------------------------------------------------------------------- sections
def _arm(r: _Reader) -> Arm:
    return Arm(
        lengths=r.pair("lengths", required=True, positive=True),
        masses=r.pair("masses", required=True, positive=True),
        gravity=r.number("gravity", default=9.81, minimum=0.0),
        actuation=r.choice("actuation", ACTUATIONS, default="absolute"),
    )


def _endpoint(r: _Reader, arm: Arm) -> Endpoint:
    has_xy, has_q = r.has("xy"), r.has("q")
    if has_xy == has_q:
        r.fail("give exactly one of xy (a point, solved by IK) or q (absolute angles)")
    velocity = r.pair("velocity") or (0.0, 0.0)
    hold = r.boolean("hold", False)
    if hold and any(velocity):
        r.fail("a hold ends at rest: give no velocity (or zero)", r.key("hold"))
    if has_q:
        if r.has("elbow"):
            r.fail("elbow goes with xy only", r.key("elbow"))
        q = r.pair("q")
        return Endpoint(q=q, velocity=velocity, hold=hold)
    xy = r.pair("xy")
    elbow = r.choice("elbow", ELBOWS, default="positive")
    try:
        q = arm.ik(xy, elbow)
    except UnreachableError as error:
        r.fail(str(error), r.key("xy"))
    return Endpoint(q=(float(q[0]), float(q[1])), velocity=velocity, xy=xy, elbow=elbow, hold=hold)


def _duration(source, data) -> Duration:
    if isinstance(data, dict):
        r = _reader(source, "duration", data, ("free", "min", "max", "guess"))
        if r.raw("free", required=True) is not True:
            r.fail("expected true (write a number for a fixed duration)", "duration.free")
        low = r.number("min", default=0.2, minimum=0.0, strict_min=True)
        high = r.number("max", default=5.0, minimum=0.0, strict_min=True)
        if high < low:
            r.fail(f"must be >= duration.min ({low:g}), got {high:g}", "duration.max")
        guess = r.number("guess", default=math.sqrt(low * high), minimum=0.0, strict_min=True)
        if not low <= guess <= high:
            r.fail(f"must lie in [duration.min, duration.max] = [{low:g}, {high:g}], got {guess:g}", "duration.guess")
        r.done()
        return Duration(free=True, min=low, max=high, guess=guess)
    fake = _Reader(source, "", {"duration": data})
    value = fake.number("duration", required=True, minimum=0.0, strict_min=True)
    return Duration(free=False, value=value)


def _controller(source, key, data) -> Controller:
    r = _reader(source, key, data, ())
    kind = r.choice("kind", CONTROLLER_KINDS, required=True)
    allowed = {
        "virtual-spring": {"stiffness", "damping", "feedforward", "gravity_compensation"},
        "joint-pd": {"kp", "kd", "feedforward", "gravity_compensation"},
        "computed-torque": {"kp", "kd"},
    }[kind]
    r.known = tuple(sorted(allowed | {"kind"}))
    gains = []
    for name in sorted(allowed):
        if not r.has(name):
            continue
        if name in ("feedforward", "gravity_compensation"):
            gains.append((name, r.boolean(name, False)))
        else:
            value = r.raw(name)
            if isinstance(value, (list, tuple)):
                gains.append((name, _pair(r, r.key(name), value, minimum=0.0)))
            else:
                gains.append((name, _number(r, r.key(name), value, minimum=0.0)))
    r.done()
    return Controller(kind=kind, gains=tuple(gains))


def _tracking(source, data) -> Tracking:
    r = _reader(
        source, "tracking", data, ("rate_hz", "engine", "controllers", "plant", "disturbance", "settle", "noise", "seed", "max_rms_m")
    )
    rate = r.number("rate_hz", default=1000.0, minimum=1.0)
    engine = r.choice("engine", ENGINES, default="builtin")
    if engine == "mujoco":
        from .mujoco_engine import INSTALL_HINT, available

        if not available():
            r.fail(f"mujoco is not installed: {INSTALL_HINT}", "tracking.engine")
    controllers = ()
    raw = r.raw("controllers")
    if raw is not None:
        if not isinstance(raw, list) or not raw:
            r.fail("expected a non-empty list of controllers", "tracking.controllers")
        controllers = tuple(_controller(source, f"tracking.controllers[{i}]", c) for i, c in enumerate(raw))
    plant = ()
    sub = r.sub("plant")
    if sub is not None:
        sub.known = ("lengths", "masses", "gravity")
        changes = {}
        for name in ("lengths", "masses"):
            value = sub.pair(name, positive=True)
            if value is not None:
                changes[name] = value
        if sub.has("gravity"):
            changes["gravity"] = sub.number("gravity", minimum=0.0)
        sub.done()
        plant = tuple(sorted(changes.items()))
    disturbance = None
    sub = r.sub("disturbance")
    if sub is not None:
        sub.known = ("force", "start", "duration")
        disturbance = Disturbance(
            force=sub.pair("force", required=True),
            start=sub.number("start", required=True, minimum=0.0),
            duration=sub.number("duration", required=True, minimum=0.0, strict_min=True),
        )
        sub.done()
    settle = r.number("settle", default=0.5, minimum=0.0)
    noise = r.number("noise", default=0.0, minimum=0.0)
    seed = r.number("seed", default=0, minimum=0, integer=True)
    max_rms = r.number("max_rms_m", default=0.005, minimum=0.0, strict_min=True)
    r.done()
    return Tracking(
        rate_hz=rate, controllers=controllers, plant=plant, disturbance=disturbance, settle=settle, noise=noise, seed=seed, engine=engine,
        max_rms_m=max_rms,
    )


TOP_KEYS = ("name", "arm", "start", "goal", "duration", "cost", "limits", "obstacles", "transcription", "tracking", "search")
SEARCH_MODES = ("global", "local")


def parse_problem(data: Any, source: str = "<problem>", default_name: str = "problem") -> Problem:
    """Build a :class:`Problem` from parsed YAML ``data``; ``source`` names it in errors."""
    top = _reader(source, "", data, TOP_KEYS)
    name = top.raw("name")
    if name is None:
        name = default_name
    elif not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\0") or name in (".", ".."):
        top.fail("expected a non-empty string usable as a folder name", "name")
    arm_reader = top.sub("arm", required=True)
    arm_reader.known = ("lengths", "masses", "gravity", "actuation")
    arm = _arm(arm_reader)
    arm_reader.done()

    endpoints = {}
    for which in ("start", "goal"):
        r = top.sub(which, required=True)
        r.known = ("xy", "q", "elbow", "velocity", "hold")
        endpoints[which] = _endpoint(r, arm)
        r.done()

    if not top.has("duration"):
        top.fail("missing required key", "duration")
    duration = _duration(source, top.raw("duration"))

    cost = Cost()
    r = top.sub("cost")
    if r is not None:
        r.known = ("effort", "time")
        cost = Cost(effort=r.number("effort", default=1.0, minimum=0.0), time=r.number("time", default=0.0, minimum=0.0))
        r.done()
        if cost.effort == 0 and cost.time == 0:
            r.fail("at least one of cost.effort and cost.time must be > 0", "cost")
        if cost.time > 0 and not duration.free:
            r.fail("a time weight needs a free duration (duration: {free: true, ...})", "cost.time")

    limits = Limits()
    r = top.sub("limits")
    if r is not None:
        r.known = ("torque", "velocity", "elbow")
        elbow = r.pair("elbow")
        if elbow is not None and elbow[0] > elbow[1]:
            r.fail(f"lower bound {elbow[0]:g} is above upper bound {elbow[1]:g}", "limits.elbow")
        limits = Limits(torque=r.pair("torque", positive=True), velocity=r.pair("velocity", positive=True), elbow=elbow)
        r.done()

    obstacles = []
    raw = top.raw("obstacles")
    if raw is not None:
        if not isinstance(raw, list):
            top.fail(f"expected a list of obstacles, got {_kind(raw)}", "obstacles")
        for i, item in enumerate(raw):
            r = _reader(source, f"obstacles[{i}]", item, ("center", "radius"))
            obstacles.append(
                Obstacle(center=r.pair("center", required=True), radius=r.number("radius", required=True, minimum=0.0, strict_min=True))
            )
            r.done()

    transcription = Transcription()
    r = top.sub("transcription")
    if r is not None:
        r.known = ("method", "intervals", "degree", "solver", "dynamics", "jit", "tolerance", "refine", "max_intervals")
        method = r.choice("method", METHODS, default="hermite-simpson")
        degree = r.number("degree", minimum=1, maximum=9, integer=True)
        if degree is not None and method != "radau":
            r.fail("degree goes with method: radau only", "transcription.degree")
        intervals = r.number("intervals", default=50, minimum=1, maximum=5000, integer=True)
        cap = r.number("max_intervals", minimum=1, maximum=5000, integer=True)
        if cap is not None and cap < intervals:
            r.fail(f"must be >= transcription.intervals ({intervals}), got {cap}", "transcription.max_intervals")
        transcription = Transcription(
            method=method,
            intervals=intervals,
            tolerance=r.number("tolerance", default=1e-5, minimum=0.0, strict_min=True),
            refine=r.boolean("refine", True),
            max_intervals=cap,
            degree=degree if degree is not None else (3 if method == "radau" else None),
            solver=r.choice("solver", SOLVERS, default="auto"),
            dynamics=r.choice("dynamics", DYNAMICS, default="explicit"),
            jit=r.boolean("jit", False),
        )
        r.done()

    search = Search()
    r = top.sub("search")
    if r is not None:
        r.known = ("mode", "starts", "seed", "budget_s")
        search = Search(
            mode=r.choice("mode", SEARCH_MODES, default="global"),
            starts=r.number("starts", minimum=1, maximum=100000, integer=True),
            seed=r.number("seed", default=0, minimum=0, maximum=2**32 - 1, integer=True),
            budget_s=r.number("budget_s", minimum=0.0, strict_min=True, maximum=86400.0),
        )
        r.done()

    tracking = None
    if top.has("tracking"):
        tracking = _tracking(source, top.raw("tracking"))
    top.done()

    problem = Problem(
        name=name,
        arm=arm,
        start=endpoints["start"],
        goal=endpoints["goal"],
        duration=duration,
        cost=cost,
        limits=limits,
        obstacles=tuple(obstacles),
        transcription=transcription,
        tracking=tracking,
        source=source,
        search=search,
    )
    _check_consistency(problem)
    return problem


def _check_consistency(problem: Problem):
    """Input errors that need more than one key: endpoints inside obstacles or outside limits."""
    source = problem.source
    if problem.start.hold and problem.transcription.method == "radau":
        raise ProblemError(
            f"{source}: start.hold: radau has no torque variable at the start (its torque there is extrapolated); "
            "use hermite-simpson or trapezoidal"
        )
    for which in ("start", "goal"):
        endpoint = getattr(problem, which)
        key = f"{which}.xy" if endpoint.xy is not None else f"{which}.q"
        tip = problem.arm.fk(endpoint.q)
        for i, obstacle in enumerate(problem.obstacles):
            if np.hypot(*(tip - obstacle.center)) < obstacle.radius:
                raise ProblemError(
                    f"{source}: {key}: the end effector at ({tip[0]:.3g}, {tip[1]:.3g}) lies inside obstacles[{i}]"
                )
        if problem.limits.elbow is not None:
            low, high = problem.limits.elbow
            theta = endpoint.q[1] - endpoint.q[0]
            if not low <= theta <= high:
                raise ProblemError(
                    f"{source}: {key}: elbow angle q2 - q1 = {theta:.4g} rad is outside limits.elbow [{low:g}, {high:g}]"
                )
        if problem.limits.velocity is not None:
            if np.any(np.abs(endpoint.velocity) > np.array(problem.limits.velocity)):
                raise ProblemError(f"{source}: {which}.velocity: exceeds limits.velocity {list(problem.limits.velocity)}")


def load_problem(path) -> Problem:
    """Read and validate a problem file (YAML). Raises :class:`armopt.ProblemError`."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ProblemError(f"{source}: no such file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as error:
        raise ProblemError(f"{source}: cannot read: {error.__class__.__name__}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(error, "problem", None) or "invalid YAML"
        raise ProblemError(f"{source}: {where}invalid YAML: {problem}") from None
    if isinstance(data, dict) and "sweep" in data:
        raise ProblemError(f"{source}: sweep: this is a sweep file; run it with armopt batch")
    return parse_problem(data, source, default_name=path.stem)
