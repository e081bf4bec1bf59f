"""Problem files: the YAML format of docs/interface and a strict loader.

:func:`load_problem` reads a file into a frozen :class:`Problem`. Every error
is an :class:`armopt.ProblemError` with one line naming the file and the key
path, e.g. ``problems/x.yaml: goal.xy: point (3, 0) is outside the reachable
annulus 0 <= r <= 2 (r = 3)``. Nothing is silently defaulted over what the user
wrote; absent optional keys take the documented defaults.
"""

from __future__ import annotations

import math
import re
import stat
import unicodedata
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import geometry
from .arm import ELBOWS, Arm
from .dynamics import ACTUATIONS
from .errors import EXCERPT_CHARS, ProblemError, UnreachableError, display_path, excerpt
from .transcription import METHODS

SOLVERS = ("auto", "ipopt", "fatrop")
DYNAMICS = ("implicit", "explicit")
#: how Hermite-Simpson holds its midpoint state (armopt.localsolve.compressed)
FORMS = ("auto", "compressed", "separated")
CONTROLLER_KINDS = ("virtual-spring", "joint-pd", "computed-torque")
ENGINES = ("builtin", "mujoco")  # tracking.engine; mujoco is an optional extra

# ---------------------------------------------------------------------- limits
# What a problem file may ask for (docs/limits.md). Everything outside is an
# input error of one line, found before anything is built or solved.
MAX_FILE_BYTES = 1_000_000  # a problem or sweep file (the bundled ones are under 2 kB)
MAX_DEPTH = 32  # nesting of YAML mappings and lists
MAX_NODES = 20_000  # values in one YAML file (a problem has under 200)
MAX_NAME_BYTES = 200  # a problem's name is a folder name (255 bytes) with room for a __N suffix
LENGTH_RANGE = (1e-3, 1e3)  # [m] link lengths (and plant lengths)
MASS_RANGE = (1e-3, 1e6)  # [kg] link masses (and plant masses)
MAX_GRAVITY = 100.0  # [m/s^2]
MAX_PAYLOAD_INERTIA = 1e9  # [kg m^2] a payload's inertia about its centre (and plant's)
MAX_DURATION = 600.0  # [s] a fixed duration, or a free one's min, max and guess
#: [s] the shortest duration, window end, segment and gap between via points: a motion
#: of 1e-308 s "solved" to velocities of 1e306 rad/s and NaN torques; ten control ticks at 1 kHz
MIN_DURATION = 0.01
MAX_OBSTACLES = 100
MAX_CONTROLLERS = 16
RATE_RANGE = (1.0, 1e5)  # [Hz] tracking.rate_hz and --rate
MAX_SETTLE = 60.0  # [s] tracking.settle
MAX_TICKS = 500_000  # control ticks of one tracked run: (duration + settle) * rate_hz
MAX_GAIN = 1e9  # controller gains
MAX_SPEED = 1e4  # [rad/s] start and goal velocities
#: [rad] start and goal angles: 1e6 (the hardening tests' huge start) still solves or fails
#: as data; 1e16 spent 20 s on hopeless solves and 1e300 overflowed the guess into NaNs
MAX_ENDPOINT_ANGLE = 1e6
MAX_FORCE = 1e6  # [N] a disturbance's force
MAX_WEIGHT = 1e9  # cost.effort and cost.time
MAX_DISTANCE = 1e4  # [m] obstacle centres and radii (ten times the longest arm)
MAX_ANGLE = 1e3  # [rad] a box's turn
MAX_COLLOCATION = 10_000  # intervals x degree for radau (5000 x 9 took 1.3 GB and 32 s)
#: clearance rows: the most intervals a plan may reach (transcription.max_intervals) x
#: obstacles x the bodies kept out (2 links, or the tip): 60,000 built in 0.8 GB and
#: 22 s; 5000 x 100 x 2 ran out of memory (std::bad_alloc) in a traceback
MAX_CLEARANCE_ROWS = 100_000
MAX_INTEGER = 2**53  # whole numbers beyond this are not exact as floats
MAX_TRACKED = MAX_DURATION + MAX_SETTLE  # [s] a disturbance's start and length
MAX_NOISE = 1.0  # [rad] tracking.noise
MAX_SEED = 2**32 - 1  # tracking.seed and search.seed (numpy's seeds)
MAX_RMS = 10.0  # [m] tracking.max_rms_m
MAX_DEGREE = 9  # transcription.degree (radau)
MAX_INTERVALS = 5000  # transcription.intervals and max_intervals
MAX_TOLERANCE = 1.0  # [rad] transcription.tolerance
MAX_STARTS = 100_000  # search.starts
MAX_BUDGET_S = 86_400.0  # [s] search.budget_s

_FAST = getattr(yaml, "CSafeLoader", None)  # libyaml's parser when PyYAML has it: 10x faster scanning


class _StrictLoader(_FAST or yaml.SafeLoader):
    """A safe loader that also refuses duplicate keys (which PyYAML silently resolves
    last-wins). Aliases, depth and size are checked before it runs (:func:`_screen`);
    without libyaml, its own composer checks aliases and depth again."""

    _depth = 0

    def compose_node(self, parent, index):  # the pure-Python composer only
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, _alias_message(event), event.start_mark)
        if self._depth >= MAX_DEPTH:
            raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    continue  # the base class refuses unhashable keys with its own message
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {excerpt(key)}", key_node.start_mark)
        return super().construct_mapping(node, deep)


# Numbers as YAML 1.2 reads them, not PyYAML's YAML 1.1: ``1e-06`` and ``1.0e9`` are
# numbers (1.1 wants a dot and a signed exponent, and made them strings: the
# docs' own ``tolerance: 1e-06`` failed), ``1:30`` is not 90 (base 60) and ``010``
# is not 8 (octal): both are strings, so the loader names them.
_INT = re.compile(r"^(?:[-+]?(?:0|[1-9][0-9_]*)|0x[0-9a-fA-F_]+)$")
_FLOAT = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9][0-9_]*(?:\.[0-9_]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")]
    for first, resolvers in _StrictLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+.0123456789"))


def _alias_message(event) -> str:
    return f"aliases (*{excerpt(event.anchor)[1:-1]}) are not allowed in armopt files; write the value out"


def _screen(text: str) -> None:
    """Scan ``text``'s events (fast, without building anything) and refuse aliases
    (``*name``: a few lines of them make billions of nodes for whatever walks the
    result), nesting deeper than MAX_DEPTH and more than MAX_NODES values (building
    each costs Python time: half a million took a minute)."""
    depth = nodes = 0
    for event in yaml.parse(text, Loader=_FAST or yaml.SafeLoader):
        if isinstance(event, yaml.AliasEvent):
            raise yaml.composer.ComposerError(None, None, _alias_message(event), event.start_mark)
        if isinstance(event, yaml.NodeEvent):
            nodes += 1
            if nodes > MAX_NODES:
                raise yaml.composer.ComposerError(None, None, f"more than {MAX_NODES:,} values", event.start_mark)
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels", event.start_mark)
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1


def parse_yaml(text: str, source: str):
    """Parse ``text`` with the strict loader; errors are one-line ProblemErrors."""
    try:
        _screen(text)
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(error, "problem", None)
        if problem is None and isinstance(error, yaml.reader.ReaderError):  # a control character, a bad byte
            character = error.character if isinstance(error.character, int) else ord(error.character or "\0")
            line = text.count("\n", 0, error.position) + 1
            where = f"line {line}: "
            problem = f"character #x{character:04x}: {error.reason}"
        problem = problem or "invalid YAML"
        raise ProblemError(f"{source}: {where}invalid YAML: {excerpt(problem)[1:-1] if len(problem) > 200 else problem}") from None
    except ValueError as error:  # e.g. an integer of 5000 digits (Python's int refuses to read it)
        digits = "digits" in str(error)
        raise ProblemError(f"{source}: invalid YAML: " + ("a number with more digits than Python reads (4300)" if digits else
                           f"{error.__class__.__name__}: {excerpt(str(error))}")) from None
    except (RecursionError, MemoryError) as error:
        raise ProblemError(f"{source}: invalid YAML: {error.__class__.__name__}: {excerpt(str(error))}") from None


def read_yaml(path, source: str | None = None):
    """Read and parse a YAML file of at most MAX_FILE_BYTES; only regular files."""
    if not str(path):
        raise ProblemError(f"{source or repr('')}: no such file (an empty path)")
    path = Path(path)
    source = source or display_path(path)
    try:
        mode = path.stat().st_mode
        if stat.S_ISDIR(mode):
            raise ProblemError(f"{source}: cannot read: it is a folder")
        if not stat.S_ISREG(mode):  # a FIFO or a device could block or never end
            raise ProblemError(f"{source}: cannot read: not a regular file")
        with path.open("rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
    except ProblemError:
        raise
    except FileNotFoundError:
        raise ProblemError(f"{source}: no such file") from None
    except OSError as error:  # a symlink loop, no permission, ...
        raise ProblemError(f"{source}: cannot read: {error.strerror or error.__class__.__name__}") from None
    except ValueError:  # a NUL byte in the path
        raise ProblemError(f"{source}: cannot read: the path holds a NUL byte") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ProblemError(f"{source}: cannot read: larger than the limit of {MAX_FILE_BYTES:,} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ProblemError(f"{source}: cannot read: not UTF-8 text (a binary file?)") from None
    return parse_yaml(text, source)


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
class Via:
    """A point the end effector passes on the way (docs/phases.md): ``xy`` [m], at
    ``time`` [s] from the start (None: the planner chooses), on the ``elbow``
    branch (None: either), with end-effector ``velocity`` [m/s] (None: any)."""

    xy: tuple[float, float]
    time: float | None = None
    elbow: str | None = None
    velocity: tuple[float, float] | None = None


@dataclass(frozen=True)
class Duration:
    """Fixed (``free=False``: ``value``) or free within [``min``, ``max``], guessed at ``guess`` [s]."""

    free: bool
    value: float | None = None
    min: float | None = None
    max: float | None = None
    guess: float | None = None


@dataclass(frozen=True)
class Stop:
    """One goal of a sequence (``goals:``, docs/phases.md): reached at rest at the end
    of its segment, whose duration is ``duration``, then held for ``dwell`` [s]. A
    dwell makes ``endpoint.hold`` true: the arm arrives and leaves with the holding torque."""

    endpoint: Endpoint
    duration: Duration
    dwell: float = 0.0


@dataclass(frozen=True)
class Cost:
    effort: float = 1.0  # weight of the integral of tau^T tau
    time: float = 0.0  # weight of the duration [per s]


@dataclass(frozen=True)
class Limits:
    torque: tuple[float, float] | None = None  # |tau_i| <= [N m]
    velocity: tuple[float, float] | None = None  # |qd_i| <= [rad/s]
    elbow: tuple[float, float] | None = None  # bounds on q2 - q1 [rad]
    #: joint ranges ((q1min, q1max), (q2min, q2max)) on the absolute angles [rad]
    angles: tuple[tuple[float, float], tuple[float, float]] | None = None
    torque_rate: tuple[float, float] | None = None  # |d tau_i / dt| <= [N m/s]


SHAPES = ("circle", "box", "wall")
COLLISIONS = ("arm", "end-effector")


@dataclass(frozen=True)
class Obstacle:
    """A convex keep-out shape (docs/collision.md).

    - ``circle``: ``center`` [m], ``radius`` [m] > 0;
    - ``box``: ``center`` [m], ``size`` (w, h) [m] > 0, ``angle`` [rad] anticlockwise;
    - ``wall``: the half-plane behind the line through ``point`` [m] with unit
      ``normal`` pointing into the free side.

    For a box ``radius`` is its circumscribed radius and for a wall ``center`` is
    its ``point`` and ``radius`` 0, so code that only knows circles still runs
    (the guess heuristics); exact distances are :mod:`armopt.geometry`'s.
    """

    center: tuple[float, float]
    radius: float
    shape: str = "circle"
    size: tuple[float, float] | None = None
    angle: float = 0.0
    point: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None

    @classmethod
    def box(cls, center, size, angle: float = 0.0) -> "Obstacle":
        size = (float(size[0]), float(size[1]))
        return cls(center=tuple(center), radius=0.5 * math.hypot(*size), shape="box", size=size, angle=float(angle))

    @classmethod
    def wall(cls, point, normal) -> "Obstacle":
        length = math.hypot(*normal)
        unit = (normal[0] / length, normal[1] / length)
        return cls(center=tuple(point), radius=0.0, shape="wall", point=tuple(point), normal=unit)


@dataclass(frozen=True)
class Transcription:
    method: str = "hermite-simpson"
    intervals: int = 50
    degree: int | None = None  # radau only; default 3
    solver: str = "auto"  # auto | ipopt | fatrop (see armopt.planner.choose_solver)
    dynamics: str = "explicit"  # explicit (qdd = M^-1 (S tau - c - G) substituted; the default) | implicit
    #: Hermite-Simpson's midpoint state: ``compressed`` (the Hermite cubic's, an
    #: expression), ``separated`` (a variable and its row), ``auto`` (see
    #: armopt.localsolve.compressed)
    form: str = "auto"
    #: compile the NLP's stage derivatives to C, kept in a cache (armopt.compiled):
    #: ``auto`` where there is a C compiler and a cache folder, ``True`` always
    #: (an error without a compiler), ``False`` never
    jit: bool | str = "auto"
    tolerance: float = 1e-5  # local state error per interval [rad] (docs/accuracy.md)
    refine: bool = True  # refine the mesh until every interval meets the tolerance
    max_intervals: int | None = None  # the cap on refinement; None: max(400, intervals)
    #: each interval's fraction of the duration (set by refinement; None: uniform)
    mesh: tuple | None = None
    #: with via points or goals, each phase's intervals (set by refinement; then
    #: ``mesh`` holds each interval's fraction of its phase's duration)
    phase_intervals: tuple | None = None

    @property
    def interval_cap(self) -> int:
        return self.max_intervals if self.max_intervals is not None else max(400, self.intervals)


@dataclass(frozen=True)
class Search:
    """How hard to look for the best local optimum (see armopt.search).

    ``mode``: ``global`` (the default: screen many starts, refine the best) or
    ``local`` (one guess in the base class; 6 with a free duration or obstacles, see
    :func:`armopt.searchspace.candidate_guesses`); ``starts``: starts actually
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
    #: which bodies keep out of the obstacles: ``arm`` (both link capsules) or ``end-effector`` (the tip)
    collision: str = "arm"
    transcription: Transcription = field(default_factory=Transcription)
    tracking: Tracking | None = None
    source: str | None = None
    search: Search = field(default_factory=Search)
    #: points passed on the way, in order (docs/phases.md)
    via: tuple[Via, ...] = ()
    #: a sequence of goals (``goals:``); then ``goal`` is the last one and ``duration`` the whole cycle's
    goals: tuple[Stop, ...] = ()

    def with_changes(self, **changes) -> "Problem":
        return replace(self, **changes)

    def with_jit(self) -> "Problem":
        """The same problem with ``transcription.jit`` on."""
        return replace(self, transcription=replace(self.transcription, jit=True))


# ---------------------------------------------------------------------- parsing helpers
def _closest(word: str, words: list[str], cutoff: float = 0.75) -> str | None:
    """The one of ``words`` that ``word`` looks like a misspelling of, or None
    (``cutoff``: difflib's similarity ratio at least; a two-letter key with one
    letter wrong has 0.5)."""
    import difflib  # only for a bad file: 1 ms of import a process would pay for nothing

    close = difflib.get_close_matches(word, words, n=1, cutoff=cutoff)
    return close[0] if close else None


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
                misspelt = self._spelt_like(name)
                if misspelt is not None:  # name the key the file has, not only the one it lacks
                    self.fail(f"unknown key (did you mean {name}, which is required?)", self.key(misspelt))
                strange = [k for k in self.data if k not in self.known] if self.known else []
                if strange:  # too unlike to be sure (arn for arm), but likely the one meant
                    label = _key_text(strange[0])
                    self.fail(f"unknown key ({name}, which is required, is missing; expected one of: {', '.join(sorted(self.known))})",
                              self.key(str(label)))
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

    def pair(self, name, required=False, positive=False, minimum=None, maximum=None, physical=None):
        value = self.raw(name, required)
        if value is None:
            if name in self.data:
                self.fail("expected a list of 2 numbers, got null", self.key(name))
            return None
        return _pair(self, self.key(name), value, positive, minimum, maximum, physical)

    def choice(self, name, options, default=None, required=False):
        value = self.raw(name, required)
        if value is None:
            if name in self.data:
                self.fail(f"expected one of {', '.join(options)}, got null", self.key(name))
            return default
        if not isinstance(value, str) or value not in options:
            self.fail(f"expected one of {', '.join(options)}, got {excerpt(value)}", self.key(name))
        return value

    def boolean(self, name, default):
        value = self.raw(name)
        if value is None:
            return default
        if isinstance(value, np.bool_):
            value = bool(value)
        if not isinstance(value, bool):
            self.fail(f"expected true or false, got {excerpt(value)}", self.key(name))
        return value

    def boolean_or_auto(self, name, default):
        if self.raw(name) == "auto":
            return "auto"
        value = self.raw(name)
        if value is not None and not isinstance(value, (bool, np.bool_)):
            self.fail(f"expected true, false or auto, got {excerpt(value)}", self.key(name))
        return self.boolean(name, default)

    def _spelt_like(self, name: str) -> str | None:
        """A key of the file that is not a known one and looks like ``name`` (a misspelling), or None."""
        return _closest(name, [k for k in self.data if isinstance(k, str) and k not in self.known and k != name and len(k) <= EXCERPT_CHARS])

    def done(self):
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            key = unknown[0]
            label = _key_text(key)
            close = _closest(label, [str(k) for k in self.known])
            hint = f"did you mean {close}? " if close else ""
            self.fail(f"unknown key ({hint}expected one of: {', '.join(sorted(self.known))})", self.key(str(label)))

    known: tuple = ()


def _key_text(key) -> str:
    """A key as the file spells it: ``null``, ``true``, ``3`` for YAML's non-string keys."""
    if key is None or isinstance(key, bool):
        return {None: "null", True: "true", False: "false"}[key]
    if isinstance(key, (int, float)):
        return f"{key:g}" if isinstance(key, float) else str(key)
    return key if isinstance(key, str) and len(key) <= EXCERPT_CHARS and key.isprintable() else excerpt(key)


def _kind(value) -> str:
    if value is None:
        return "null"
    return {dict: "a mapping", list: "a list", tuple: "a list", str: "a string", bool: "a boolean"}.get(type(value), type(value).__name__)


def bound_text(value: float, integer: bool = False) -> str:
    """A bound as errors and the format's docs spell it: a whole number's every digit
    (the seeds' 4294967295), else ``%g``."""
    return str(int(value)) if integer else f"{value:g}"


def _number(reader, key, value, minimum=None, maximum=None, strict_min=False, integer=False):
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, (np.integer, np.floating)):  # numpy scalars are numbers too
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        reader.fail(f"expected a number, got {_kind(value)} {excerpt(value)}" if isinstance(value, str) else f"expected a number, got {_kind(value)}", key)
    if isinstance(value, int) and abs(value) > MAX_INTEGER:
        reader.fail(f"expected a number of sensible size, got {excerpt(value)}", key)
    if integer and (not isinstance(value, int) and not float(value).is_integer()):
        reader.fail(f"expected a whole number, got {value}", key)
    value = float(value)
    if not math.isfinite(value):
        reader.fail(f"expected a finite number, got {value}", key)
    if minimum is not None and (value <= minimum if strict_min else value < minimum):
        reader.fail(f"must be {'>' if strict_min else '>='} {bound_text(minimum, integer)}, got {value:g}", key)
    if maximum is not None and value > maximum:
        reader.fail(f"must be <= {bound_text(maximum, integer)}, got {value:g}", key)
    return int(value) if integer else value


def _pair(reader, key, value, positive=False, minimum=None, maximum=None, physical=None):
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = list(value)
    if not isinstance(value, (list, tuple)):
        reader.fail(f"expected a list of 2 numbers, got {_kind(value)}", key)
    if len(value) != 2:
        reader.fail(f"expected a list of 2 numbers, got {len(value)}", key)
    numbers = tuple(
        _number(reader, f"{key}[{i}]", v, minimum=0.0 if positive else minimum, strict_min=positive, maximum=maximum)
        for i, v in enumerate(value)
    )
    if physical is not None:
        (low, high), unit = physical
        for i, v in enumerate(numbers):
            if not low <= v <= high:
                reader.fail(f"must lie in [{low:g}, {high:g}] {unit} (a physical arm), got {v:g}", f"{key}[{i}]")
    return numbers


def _reader(source, path, data, known):
    reader = _Reader(source, path, data)
    reader.known = known
    return reader


# ---------------------------------------------------------------------- sections
LENGTHS = (LENGTH_RANGE, "m")
MASSES = (MASS_RANGE, "kg")


def _arm(r: _Reader) -> Arm:
    return Arm(
        lengths=r.pair("lengths", required=True, positive=True, physical=LENGTHS),
        masses=r.pair("masses", required=True, positive=True, physical=MASSES),
        gravity=r.number("gravity", default=9.81, minimum=0.0, maximum=MAX_GRAVITY),
        actuation=r.choice("actuation", ACTUATIONS, default="absolute"),
        link_radius=r.pair("link_radius", minimum=0.0, maximum=MAX_DISTANCE) or (0.0, 0.0),
        payload=_payload(r) or (0.0, 0.0),
    )


def _payload(r: _Reader) -> tuple[float, float] | None:
    """``payload: {mass, inertia}`` of ``r``'s mapping (an arm or a plant), both
    optional and 0 by default; None when there is no payload key."""
    sub = r.sub("payload")
    if sub is None:
        return None
    sub.known = ("mass", "inertia")
    payload = (
        sub.number("mass", default=0.0, minimum=0.0, maximum=MASS_RANGE[1]),
        sub.number("inertia", default=0.0, minimum=0.0, maximum=MAX_PAYLOAD_INERTIA),
    )
    sub.done()
    return payload


def _angle_ranges(r: _Reader):
    """``limits.angles``: two ranges ``[low, high]`` [rad], one per absolute angle,
    each bound within MAX_ANGLE and low < high; None when absent."""
    value = r.raw("angles")
    key = r.key("angles")
    if value is None:
        if r.has("angles"):
            r.fail("expected a list of 2 ranges [low, high], got null", key)
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        what = f"{len(value)} entries" if isinstance(value, (list, tuple)) else _kind(value)
        r.fail(f"expected a list of 2 ranges [[q1min, q1max], [q2min, q2max]], got {what}", key)
    ranges = []
    for i, item in enumerate(value):
        low, high = _pair(r, f"{key}[{i}]", item, minimum=-MAX_ANGLE, maximum=MAX_ANGLE)
        if not low < high:
            r.fail(f"lower bound {low:g} must be below upper bound {high:g}", f"{key}[{i}]")
        ranges.append((low, high))
    return tuple(ranges)


def _endpoint(r: _Reader, arm: Arm) -> Endpoint:
    has_xy, has_q = r.has("xy"), r.has("q")
    if has_xy == has_q:
        r.fail("give exactly one of xy (a point, solved by IK) or q (absolute angles)")
    velocity = r.pair("velocity", minimum=-MAX_SPEED, maximum=MAX_SPEED) or (0.0, 0.0)
    hold = r.boolean("hold", False)
    if hold and any(velocity):
        r.fail("a hold ends at rest: give no velocity (or zero)", r.key("hold"))
    if has_q:
        if r.has("elbow"):
            r.fail("elbow goes with xy only", r.key("elbow"))
        q = r.pair("q", minimum=-MAX_ENDPOINT_ANGLE, maximum=MAX_ENDPOINT_ANGLE)
        return Endpoint(q=q, velocity=velocity, hold=hold)
    xy = r.pair("xy")
    elbow = r.choice("elbow", ELBOWS, default="positive")
    try:
        q = arm.ik(xy, elbow)
    except UnreachableError as error:
        r.fail(str(error), r.key("xy"))
    return Endpoint(q=(float(q[0]), float(q[1])), velocity=velocity, xy=xy, elbow=elbow, hold=hold)


def _duration(source, data, key: str = "duration") -> Duration:
    if isinstance(data, dict):
        r = _reader(source, key, data, ("free", "min", "max", "guess"))
        if r.raw("free", required=True) is not True:
            r.fail("expected true (write a number for a fixed duration)", f"{key}.free")
        low = r.number("min", default=0.2, minimum=MIN_DURATION, maximum=MAX_DURATION)
        high = r.number("max", default=5.0, minimum=MIN_DURATION, maximum=MAX_DURATION)
        if not high > low:
            r.fail(f"must be > {key}.min ({low:g}), got {high:g} (a fixed duration is a number: {key}: {high:g})", f"{key}.max")
        guess = r.number("guess", default=math.sqrt(low * high), minimum=MIN_DURATION, maximum=MAX_DURATION)
        if not low <= guess <= high:
            r.fail(f"must lie in [{key}.min, {key}.max] = [{low:g}, {high:g}], got {guess:g}", f"{key}.guess")
        r.done()
        return Duration(free=True, min=low, max=high, guess=guess)
    fake = _Reader(source, "", {key: data})
    value = fake.number(key, required=True, minimum=MIN_DURATION, maximum=MAX_DURATION)
    return Duration(free=False, value=value)


def _obstacle(source, key, data) -> Obstacle:
    r = _reader(source, key, data, ())
    shape = r.choice("shape", SHAPES, default="circle")
    r.known = {"circle": ("shape", "center", "radius"), "box": ("shape", "center", "size", "angle"), "wall": ("shape", "point", "normal")}[shape]
    far = dict(minimum=-MAX_DISTANCE, maximum=MAX_DISTANCE)
    if shape == "circle":
        obstacle = Obstacle(
            center=r.pair("center", required=True, **far),
            radius=r.number("radius", required=True, minimum=0.0, strict_min=True, maximum=MAX_DISTANCE),
        )
    elif shape == "box":
        obstacle = Obstacle.box(
            r.pair("center", required=True, **far),
            r.pair("size", required=True, positive=True, maximum=MAX_DISTANCE),
            r.number("angle", default=0.0, minimum=-MAX_ANGLE, maximum=MAX_ANGLE),
        )
    else:
        point, normal = r.pair("point", required=True, **far), r.pair("normal", required=True, **far)
        if math.hypot(*normal) == 0.0:
            r.fail("must not be zero (it points into the free side)", r.key("normal"))
        obstacle = Obstacle.wall(point, normal)
    r.done()
    return obstacle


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
            if isinstance(value, (list, tuple, np.ndarray)):
                gains.append((name, _pair(r, r.key(name), value, minimum=0.0, maximum=MAX_GAIN)))
            else:
                gains.append((name, _number(r, r.key(name), value, minimum=0.0, maximum=MAX_GAIN)))
    r.done()
    return Controller(kind=kind, gains=tuple(gains))


def _tracking(source, data) -> Tracking:
    r = _reader(
        source, "tracking", data, ("rate_hz", "engine", "controllers", "plant", "disturbance", "settle", "noise", "seed", "max_rms_m")
    )
    rate = r.number("rate_hz", default=1000.0, minimum=RATE_RANGE[0], maximum=RATE_RANGE[1])
    engine = r.choice("engine", ENGINES, default="builtin")
    if engine == "mujoco":
        from .mujoco_engine import INSTALL_HINT, available

        if not available():
            r.fail(f"mujoco is not installed: {INSTALL_HINT}", "tracking.engine")
    controllers = ()
    raw = r.raw("controllers")
    if raw is not None:
        if not isinstance(raw, (list, tuple)) or not raw:
            r.fail("expected a non-empty list of controllers", "tracking.controllers")
        if len(raw) > MAX_CONTROLLERS:
            r.fail(f"{len(raw)} controllers is over the limit of {MAX_CONTROLLERS}", "tracking.controllers")
        controllers = tuple(_controller(source, f"tracking.controllers[{i}]", c) for i, c in enumerate(raw))
    plant = ()
    sub = r.sub("plant")
    if sub is not None:
        sub.known = ("lengths", "masses", "gravity", "payload")
        changes = {}
        for name, physical in (("lengths", LENGTHS), ("masses", MASSES)):
            value = sub.pair(name, positive=True, physical=physical)
            if value is not None:
                changes[name] = value
        if sub.has("gravity"):
            changes["gravity"] = sub.number("gravity", minimum=0.0, maximum=MAX_GRAVITY)
        payload = _payload(sub)
        if payload is not None:  # the plant's whole payload: what it omits is 0, not the planned one's
            changes["payload"] = payload
        sub.done()
        plant = tuple(sorted(changes.items()))
    disturbance = None
    sub = r.sub("disturbance")
    if sub is not None:
        sub.known = ("force", "start", "duration")
        disturbance = Disturbance(
            force=sub.pair("force", required=True, minimum=-MAX_FORCE, maximum=MAX_FORCE),
            start=sub.number("start", required=True, minimum=0.0, maximum=MAX_TRACKED),
            duration=sub.number("duration", required=True, minimum=0.0, strict_min=True, maximum=MAX_TRACKED),
        )
        sub.done()
    settle = r.number("settle", default=0.5, minimum=0.0, maximum=MAX_SETTLE)
    noise = r.number("noise", default=0.0, minimum=0.0, maximum=MAX_NOISE)
    seed = r.number("seed", default=0, minimum=0, maximum=MAX_SEED, integer=True)
    max_rms = r.number("max_rms_m", default=0.005, minimum=0.0, strict_min=True, maximum=MAX_RMS)
    r.done()
    return Tracking(
        rate_hz=rate, controllers=controllers, plant=plant, disturbance=disturbance, settle=settle, noise=noise, seed=seed, engine=engine,
        max_rms_m=max_rms,
    )


TOP_KEYS = (
    "name", "arm", "start", "goal", "duration", "cost", "limits", "obstacles", "collision", "transcription", "tracking", "search",
    "via", "goals",
)
SEARCH_MODES = ("global", "local")


def parse_problem(data: Any, source: str = "<problem>", default_name: str = "problem") -> Problem:
    """Build a :class:`Problem` from parsed YAML ``data``; ``source`` names it in errors."""
    top = _reader(source, "", data, TOP_KEYS)
    name = top.raw("name")
    if name is None:
        name = folder_name(default_name)
    elif not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\0") or name in (".", ".."):
        top.fail("expected a non-empty string usable as a folder name", "name")
    elif not name.isprintable():
        top.fail(f"a folder name may not hold control characters, got {excerpt(name)}", "name")
    size = len(name.encode("utf-8", "surrogateescape"))
    if size > MAX_NAME_BYTES:
        what = "name" if top.has("name") else "name (from the file's name)"
        top.fail(f"{what} is {size} bytes, over the limit of {MAX_NAME_BYTES} (a folder name); give a shorter name", "name")
    arm_reader = top.sub("arm", required=True)
    arm_reader.known = ("lengths", "masses", "gravity", "actuation", "link_radius", "payload")
    arm = _arm(arm_reader)
    arm_reader.done()

    sequence = top.has("goals")
    if sequence and top.has("goal"):
        top.fail("give goal (one reach) or goals (a sequence), not both", "goals")
    endpoints = {}
    for which in ("start",) if sequence else ("start", "goal"):
        r = top.sub(which, required=True)
        r.known = ("xy", "q", "elbow", "velocity", "hold")
        endpoints[which] = _endpoint(r, arm)
        r.done()

    stops = ()
    if sequence:
        if top.has("duration"):
            top.fail("with goals, each goal gives its own segment's duration (goals[i].duration)", "duration")
        stops = _goals(source, top.raw("goals"), arm)
        endpoints["goal"] = stops[-1].endpoint
        duration = sequence_duration(stops)
    else:
        duration = _duration(source, top.raw("duration", required=True))
    via = ()
    if top.has("via") and top.raw("via") is None:
        pass  # an empty list, as an empty obstacles: is (a template's list with its items commented out)
    elif top.has("via"):
        if sequence:
            top.fail("via points go with goal, not with goals (make a point a goal of the sequence instead)", "via")
        via = _via(source, top.raw("via"), arm, duration)

    cost = Cost()
    r = top.sub("cost")
    if r is not None:
        r.known = ("effort", "time")
        cost = Cost(effort=r.number("effort", default=1.0, minimum=0.0, maximum=MAX_WEIGHT),
                    time=r.number("time", default=0.0, minimum=0.0, maximum=MAX_WEIGHT))
        r.done()
        if cost.effort == 0 and cost.time == 0:
            r.fail("at least one of cost.effort and cost.time must be > 0", "cost")
        if cost.time > 0 and not duration.free:
            r.fail("a time weight needs a free duration (duration: {free: true, ...})", "cost.time")

    limits = Limits()
    r = top.sub("limits")
    if r is not None:
        r.known = ("torque", "velocity", "elbow", "angles", "torque_rate")
        elbow = r.pair("elbow")
        if elbow is not None and elbow[0] > elbow[1]:
            r.fail(f"lower bound {elbow[0]:g} is above upper bound {elbow[1]:g}", "limits.elbow")
        limits = Limits(
            torque=r.pair("torque", positive=True), velocity=r.pair("velocity", positive=True), elbow=elbow,
            angles=_angle_ranges(r), torque_rate=r.pair("torque_rate", positive=True),
        )
        r.done()

    obstacles = []
    raw = top.raw("obstacles")
    if raw is not None:
        if not isinstance(raw, (list, tuple)):
            top.fail(f"expected a list of obstacles, got {_kind(raw)}", "obstacles")
        if len(raw) > MAX_OBSTACLES:
            top.fail(f"{len(raw):,} obstacles is over the limit of {MAX_OBSTACLES}", "obstacles")
        obstacles = [_obstacle(source, f"obstacles[{i}]", item) for i, item in enumerate(raw)]
    collision = top.choice("collision", COLLISIONS, default="arm")

    transcription = Transcription()
    r = top.sub("transcription")
    if r is not None:
        r.known = ("method", "intervals", "degree", "solver", "dynamics", "form", "jit", "tolerance", "refine", "max_intervals")
        method = r.choice("method", METHODS, default="hermite-simpson")
        degree = r.number("degree", minimum=1, maximum=MAX_DEGREE, integer=True)
        if degree is not None and method != "radau":
            r.fail("degree goes with method: radau only", "transcription.degree")
        form = r.choice("form", FORMS, default="auto")
        if form != "auto" and method != "hermite-simpson":
            r.fail("form goes with method: hermite-simpson only", "transcription.form")
        intervals = r.number("intervals", default=50, minimum=1, maximum=MAX_INTERVALS, integer=True)
        cap = r.number("max_intervals", minimum=1, maximum=MAX_INTERVALS, integer=True)
        if cap is not None and cap < intervals:
            r.fail(f"must be >= transcription.intervals ({intervals}), got {cap}", "transcription.max_intervals")
        transcription = Transcription(
            method=method,
            intervals=intervals,
            tolerance=r.number("tolerance", default=1e-5, minimum=0.0, strict_min=True, maximum=MAX_TOLERANCE),
            refine=r.boolean("refine", True),
            max_intervals=cap,
            degree=degree if degree is not None else (3 if method == "radau" else None),
            solver=r.choice("solver", SOLVERS, default="auto"),
            dynamics=r.choice("dynamics", DYNAMICS, default="explicit"),
            form=form,
            jit=r.boolean_or_auto("jit", "auto"),
        )
        r.done()
        points = transcription.intervals * (transcription.degree or 1)
        if points > MAX_COLLOCATION:
            r.fail(
                f"{transcription.intervals} intervals x degree {transcription.degree} = {points:,} collocation points "
                f"is over the limit of {MAX_COLLOCATION:,}",
                "transcription.intervals",
            )

    search = Search()
    r = top.sub("search")
    if r is not None:
        r.known = ("mode", "starts", "seed", "budget_s")
        search = Search(
            mode=r.choice("mode", SEARCH_MODES, default="global"),
            starts=r.number("starts", minimum=1, maximum=MAX_STARTS, integer=True),
            seed=r.number("seed", default=0, minimum=0, maximum=MAX_SEED, integer=True),
            budget_s=r.number("budget_s", minimum=0.0, strict_min=True, maximum=MAX_BUDGET_S),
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
        collision=collision,
        transcription=transcription,
        tracking=tracking,
        source=source,
        search=search,
        via=via,
        goals=stops,
    )
    _check_consistency(problem)
    _check_phases(problem)
    _check_clearance_size(problem)
    if tracking is not None:
        check_tracking_size(problem)
        _check_disturbance(problem)
    return problem


def _check_disturbance(problem: Problem) -> None:
    """Refuse a push that would start after every replay has ended (the longest
    duration + settle): it would never be applied, and the run would not say so."""
    spec = problem.tracking
    push = spec.disturbance if spec is not None else None
    if push is None:
        return
    end = _longest(problem) + spec.settle
    if push.start >= end:
        longest = "the window's longest duration" if problem.duration.free else "duration"
        raise ProblemError(
            f"{problem.source}: tracking.disturbance.start: {push.start:g} s is at or after the replay's end "
            f"({longest} {_longest(problem):g} s + settle {spec.settle:g} s = {end:g} s): the push would never be applied"
        )


def folder_name(text: str) -> str:
    """A default problem name from a file's stem: bytes that are not UTF-8 and
    control characters become ``_`` (a name is a folder name, printed and drawn)."""
    try:
        text = str(text).encode("utf-8", "surrogateescape").decode("utf-8", "replace").replace("\ufffd", "_")
    except UnicodeEncodeError:
        text = str(text).encode("utf-8", "replace").decode("utf-8").replace("?", "_")
    return "".join(c if c.isprintable() else "_" for c in unicodedata.normalize("NFC", text))


def _longest(problem: Problem) -> float:
    """The longest duration [s] the plan can take: the fixed one, or a free one's max."""
    return problem.duration.max if problem.duration.free else problem.duration.value


def check_tracking_size(problem: Problem, rate_hz: float | None = None, key: str | None = None) -> None:
    """Refuse a tracked run of more than MAX_TICKS control ticks: (the longest
    duration + settle) * rate. ``rate_hz`` (e.g. ``--rate``) overrides the problem's."""
    spec = problem.tracking or Tracking()
    rate = rate_hz if rate_hz is not None else spec.rate_hz
    key = key or ("tracking.rate_hz" if rate_hz is None else "--rate")
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and RATE_RANGE[0] <= rate <= RATE_RANGE[1]):
        raise ProblemError(f"{problem.source}: {key}: must lie in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}] Hz, got {excerpt(rate)}")
    longest = _longest(problem)
    ticks = math.ceil((longest + spec.settle) * rate)
    if ticks > MAX_TICKS:
        raise ProblemError(
            f"{problem.source}: {key}: (duration {longest:g} s + settle {spec.settle:g} s) x {rate:g} Hz = {ticks:,} control ticks "
            f"is over the limit of {MAX_TICKS:,}"
        )


def check_sample_size(problem: Problem, rate_hz: float | None) -> None:
    """Refuse ``--sample-rate`` samples of more than MAX_TICKS rows: the longest
    duration x ``rate_hz`` (checked before anything is solved; None: no samples)."""
    if rate_hz is None:
        return
    longest = _longest(problem)
    rows = math.floor(longest * rate_hz) + 2
    if rows > MAX_TICKS:
        raise ProblemError(f"{problem.source}: --sample-rate: duration {longest:g} s x {rate_hz:g} Hz = {rows:,} samples is over the limit of {MAX_TICKS:,}")


def as_problem(problem) -> Problem:
    """``problem`` if it is a :class:`Problem`; a mapping is parsed as a problem file's
    data; a path is loaded. Anything else is a ProblemError (for ``armopt.solve``)."""
    if isinstance(problem, Problem):
        return problem
    if isinstance(problem, dict):
        return parse_problem(problem, source="<dict>")
    if isinstance(problem, (str, Path)):
        return load_problem(problem)
    raise ProblemError(f"<problem>: expected a Problem, a mapping or a path to a problem file, got {type(problem).__name__}")


#: slack [rad] within which an end angle on a joint range's bound counts as inside it
ANGLE_SLACK = 1e-9


def turns_within(ranges, q) -> list[tuple[int, int]]:
    """For each joint i, the whole turns ``k`` (from ``k_lo`` to ``k_hi``, empty when
    ``k_lo > k_hi``) that put ``q_i + 2 pi k`` inside ``ranges[i]`` [rad]: the
    representatives of an angle known modulo 2 pi that a joint range allows."""
    out = []
    for (low, high), angle in zip(ranges, q):
        out.append((math.ceil((low - ANGLE_SLACK - angle) / (2 * math.pi)), math.floor((high + ANGLE_SLACK - angle) / (2 * math.pi))))
    return out


def _check_angle_ranges(problem: Problem):
    """The start inside ``limits.angles``; the goal, known modulo 2 pi per joint,
    with some representative inside them (and inside ``limits.elbow`` with it)."""
    ranges, source = problem.limits.angles, problem.source
    for which in ("start", "goal"):
        endpoint = getattr(problem, which)
        key = f"{which}.xy" if endpoint.xy is not None else f"{which}.q"
        if which == "start":
            for i, ((low, high), angle) in enumerate(zip(ranges, endpoint.q)):
                if not low - ANGLE_SLACK <= angle <= high + ANGLE_SLACK:
                    raise ProblemError(f"{source}: {key}: q{i + 1} = {angle:.4g} rad is outside limits.angles[{i}] [{low:g}, {high:g}]")
            continue
        turns = turns_within(ranges, endpoint.q)
        for i, ((low, high), (k_lo, k_hi)) in enumerate(zip(ranges, turns)):
            if k_lo > k_hi:
                raise ProblemError(
                    f"{source}: {key}: q{i + 1} = {endpoint.q[i]:.4g} rad plus any whole turns lies outside limits.angles[{i}] "
                    f"[{low:g}, {high:g}]"
                )
        if problem.limits.elbow is not None:
            low, high = problem.limits.elbow
            theta = endpoint.q[1] - endpoint.q[0]
            (a_lo, a_hi), (b_lo, b_hi) = turns
            # the elbow angle is theta + 2 pi (b - a): some b - a in [b_lo - a_hi, b_hi - a_lo] must fit
            fits = [d for d in range(b_lo - a_hi, b_hi - a_lo + 1)[:10_000] if low - ANGLE_SLACK <= theta + 2 * math.pi * d <= high + ANGLE_SLACK]
            if not fits:
                raise ProblemError(
                    f"{source}: {key}: no whole turns of the goal's angles lie in both limits.angles and limits.elbow "
                    f"[{low:g}, {high:g}]"
                )


def _check_clearance_size(problem: Problem) -> None:
    """Refuse more than MAX_CLEARANCE_ROWS clearance constraints on the finest mesh the plan may reach."""
    if not problem.obstacles:
        return
    tr = problem.transcription
    cap = max(tr.intervals, tr.interval_cap)
    bodies = 2 if problem.collision == "arm" else 1
    rows = cap * len(problem.obstacles) * bodies
    if rows > MAX_CLEARANCE_ROWS:
        key = "transcription.max_intervals" if tr.max_intervals is not None and tr.max_intervals > tr.intervals else "transcription.intervals"
        raise ProblemError(
            f"{problem.source}: {key}: {cap:,} intervals (the finest mesh the plan may reach) x {len(problem.obstacles)} obstacles x "
            f"{bodies} {'links' if bodies == 2 else 'tip'} = {rows:,} clearance constraints is over the limit of {MAX_CLEARANCE_ROWS:,}: "
            "give fewer intervals (transcription.max_intervals) or fewer obstacles"
        )


def _check_consistency(problem: Problem):
    """Input errors that need more than one key: endpoints inside obstacles or outside limits."""
    source = problem.source
    if problem.collision == "arm":
        # The base is part of link 1 in every configuration: no plan can clear an
        # obstacle that covers it.
        for i, obstacle in enumerate(problem.obstacles):
            gap = float(geometry.point_distance(np.zeros((1, 2)), obstacle)[0]) - problem.arm.link_radius[0]
            if gap < 0:
                key = "point" if obstacle.shape == "wall" else "center"
                raise ProblemError(
                    f"{source}: obstacles[{i}].{key}: the obstacle covers the arm's base (0, 0) "
                    f"(clearance of link 1 there {gap:.3g} m)"
                )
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
            if geometry.point_distance(tip[None, :], obstacle)[0] < 0:
                raise ProblemError(
                    f"{source}: {key}: the end effector at ({tip[0]:.3g}, {tip[1]:.3g}) lies inside obstacles[{i}]"
                )
        found = geometry.closest(problem, np.array([endpoint.q]))
        if found is not None and found.clearance < 0:
            raise ProblemError(
                f"{source}: {key}: {found.body} (radius {problem.arm.link_radius[int(found.body[-1]) - 1]:g} m) "
                f"collides with obstacles[{found.obstacle}] (clearance {found.clearance:.3g} m)"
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
    if problem.limits.angles is not None:
        _check_angle_ranges(problem)
    if problem.limits.torque_rate is not None and problem.transcription.method == "radau" and problem.transcription.degree == 1:
        raise ProblemError(
            f"{source}: limits.torque_rate: radau of degree 1 holds each interval's torque constant, so a continuous "
            "torque could never change; use degree >= 2"
        )


# ---------------------------------------------------------------------- phases: via points and goal sequences
MAX_VIA = 20  # via points of one problem
MAX_GOALS = 20  # goals of one sequence


def _via(source, data, arm: Arm, duration: Duration) -> tuple[Via, ...]:
    """``via:``, a list of points passed in order (docs/phases.md)."""
    if not isinstance(data, (list, tuple)):
        raise ProblemError(f"{source}: via: expected a list of points ({{xy: [x, y], time: t}}), got {_kind(data)}")
    if len(data) > MAX_VIA:
        raise ProblemError(f"{source}: via: {len(data)} points is over the limit of {MAX_VIA}")
    horizon = duration.max if duration.free else duration.value
    points, previous = [], None
    for i, item in enumerate(data):
        key = f"via[{i}]"
        r = _reader(source, key, item, ("xy", "time", "elbow", "velocity"))
        xy = r.pair("xy", required=True)
        elbow = r.choice("elbow", ELBOWS)
        try:
            arm.ik(xy, elbow or "positive")
        except UnreachableError as error:
            r.fail(str(error), r.key("xy"))
        time = r.number("time", minimum=MIN_DURATION)
        if time is not None and not time <= horizon - MIN_DURATION:
            what = "the longest duration (duration.max)" if duration.free else "the duration"
            r.fail(f"{time:g} s is not inside {what} (0, {horizon:g}) s by {MIN_DURATION:g} s at least", r.key("time"))
        if time is not None and previous is not None and not time >= previous[1] + MIN_DURATION:
            r.fail(f"{time:g} s is not after via[{previous[0]}].time = {previous[1]:g} s by {MIN_DURATION:g} s at least: "
                   "via points are passed in order", r.key("time"))
        if time is not None:
            previous = (i, time)
        velocity = r.pair("velocity", minimum=-MAX_SPEED, maximum=MAX_SPEED)
        r.done()
        points.append(Via(xy=xy, time=time, elbow=elbow, velocity=velocity))
    return tuple(points)


def _goals(source, data, arm: Arm) -> tuple[Stop, ...]:
    """``goals:``, a sequence of goals each reached at rest (docs/phases.md)."""
    if not isinstance(data, (list, tuple)) or not data:
        raise ProblemError(f"{source}: goals: expected a non-empty list of goals ({{xy: [x, y], duration: d}}), got {_kind(data)}")
    if len(data) > MAX_GOALS:
        raise ProblemError(f"{source}: goals: {len(data)} goals is over the limit of {MAX_GOALS}")
    stops = []
    for i, item in enumerate(data):
        key = f"goals[{i}]"
        r = _reader(source, key, item, ("xy", "elbow", "hold", "dwell", "duration"))
        xy = r.pair("xy", required=True)
        elbow = r.choice("elbow", ELBOWS, default="positive")
        try:
            q = arm.ik(xy, elbow)
        except UnreachableError as error:
            r.fail(str(error), r.key("xy"))
        dwell = r.number("dwell", default=0.0, minimum=0.0, maximum=MAX_DURATION)
        hold = r.boolean("hold", dwell > 0)
        if dwell > 0 and not hold:
            r.fail("a dwell rests with the holding torque on both sides: hold cannot be false with a dwell", r.key("hold"))
        if not r.has("duration"):
            r.fail("missing required key (the duration of the segment that ends at this goal)", r.key("duration"))
        segment = _duration(source, r.raw("duration"), r.key("duration"))
        r.done()
        endpoint = Endpoint(q=(float(q[0]), float(q[1])), xy=xy, elbow=elbow, hold=hold)
        stops.append(Stop(endpoint=endpoint, duration=segment, dwell=dwell))
    return tuple(stops)


def sequence_duration(stops) -> Duration:
    """The whole cycle's duration [s]: the segments' and the dwells', fixed if every segment's is."""
    dwell = sum(s.dwell for s in stops)
    if all(not s.duration.free for s in stops):
        return Duration(free=False, value=sum(s.duration.value for s in stops) + dwell)

    def total(field):
        return sum(getattr(s.duration, field) if s.duration.free else s.duration.value for s in stops) + dwell

    return Duration(free=True, min=total("min"), max=total("max"), guess=total("guess"))


def _check_phases(problem: Problem) -> None:
    """Input errors of via points and goal sequences that need more than one key."""
    source = problem.source
    points = [(f"via[{i}].xy", v.xy) for i, v in enumerate(problem.via)]
    points += [(f"goals[{i}].xy", s.endpoint.xy) for i, s in enumerate(problem.goals[:-1])]
    for key, xy in points:
        for j, obstacle in enumerate(problem.obstacles):
            if geometry.point_distance(np.array([xy], dtype=float), obstacle)[0] < 0:
                raise ProblemError(f"{source}: {key}: the point ({xy[0]:.3g}, {xy[1]:.3g}) lies inside obstacles[{j}]")
    if problem.limits.elbow is not None:
        low, high = problem.limits.elbow
        for i, stop in enumerate(problem.goals[:-1]):
            theta = stop.endpoint.q[1] - stop.endpoint.q[0]
            if not low <= theta <= high:
                raise ProblemError(
                    f"{source}: goals[{i}].xy: elbow angle q2 - q1 = {theta:.4g} rad is outside limits.elbow [{low:g}, {high:g}]"
                )
    phases = len(problem.via) + max(1, len(problem.goals))
    if phases > 1:
        if problem.transcription.intervals < 2 * phases:
            raise ProblemError(
                f"{source}: transcription.intervals: {problem.transcription.intervals} intervals for {phases} phases "
                "(via points or goals): give at least 2 per phase"
            )
        if problem.transcription.solver == "fatrop":
            raise ProblemError(
                f"{source}: transcription.solver: fatrop needs one stage structure; via points and goal sequences are "
                "solved with ipopt (give ipopt or auto)"
            )


def load_problem(path) -> Problem:
    """Read and validate a problem file (YAML). Raises :class:`armopt.ProblemError`."""
    source = display_path(path) if str(path) else repr("")
    data = read_yaml(path, source)
    path = Path(path)
    if isinstance(data, dict) and "sweep" in data:
        raise ProblemError(f"{source}: sweep: this is a sweep file; run it with armopt batch")
    return parse_problem(data, source, default_name=path.stem)
