"""Sweep files: one base problem and a grid over any of its fields.

    sweep:
      base: ../problems/reach.yaml        # a path (relative to this file) or an inline problem
      grid:                               # Cartesian product, in this order
        goal.xy[0]: {start: -1.5, stop: 1.5, num: 9}
        goal.xy[1]: {start: -1.5, stop: 1.5, num: 9}
        goal.elbow: [positive, negative]
      zip:                                # optional: lists of equal length, taken together
        duration: [0.8, 1.0, 1.2]
        transcription.intervals: [40, 50, 60]

Keys are dotted paths into the problem (``arm.masses``, ``duration``), with
``[i]`` for an entry of a list. Values are lists, or ranges ``{start, stop,
num}`` (both ends included) or ``{start, stop, step}``. Each point is named
``BASE__key=value__...`` (stable and readable); a point that fails validation
is an input error of its own and the rest runs.

A sweep is sized before anything is expanded (:func:`parse_sweep`), refused with
one line when it has more than ``max_points`` points, and its points are made
one at a time (:func:`iter_points`), so a large sweep never sits in memory.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import ProblemError, UnreachableError
from .problem import MAX_NAME_BYTES, Problem, _closest, display_path, excerpt, parse_problem, read_yaml

#: The most points one sweep (and, by default, one batch) may have (docs/limits.md).
MAX_POINTS = 100_000

_PART = r"[A-Za-z_][A-Za-z0-9_-]*(\[\d{1,6}\])?"
_DOTTED = re.compile(rf"^{_PART}(\.{_PART})*$")
_INDEX = re.compile(r"^(?P<key>[^\[\]]+)(\[(?P<index>\d+)\])?$")


@dataclass(frozen=True)
class Point:
    """One expanded problem, or the input error that stopped it."""

    name: str
    source: str
    values: tuple  # ((dotted key, value), ...)
    problem: Problem | None
    error: str | None = None
    #: the point's start or goal lies outside the arm's reach: expected in a goal grid, skipped
    unreachable: bool = False


def is_sweep(data) -> bool:
    return isinstance(data, dict) and "sweep" in data


class _Axis:
    """The values of one swept key: a list, or a range computed on demand."""

    def __init__(self, values=None, start=None, step=None, count=None, stop=None, linspace=False):
        self.values, self.start, self.step, self.count, self.stop, self.linspace = values, start, step, count, stop, linspace

    def __len__(self):
        return len(self.values) if self.values is not None else self.count

    def __getitem__(self, i):
        if self.values is not None:
            return self.values[i]
        if self.linspace and self.count > 1 and i == self.count - 1:
            return self.stop  # as numpy.linspace: the end exactly
        return float(self.start + i * self.step)


def _finite_number(where, name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(f"{where}.{name}: expected a number, got {excerpt(value)}")
    try:
        value = float(value)
    except OverflowError:
        value = math.inf
    if not math.isfinite(value):
        raise ProblemError(f"{where}.{name}: expected a finite number, got {excerpt(value)}")
    return value


def _axis(source, key, spec, max_points) -> _Axis:
    where = f"{source}: sweep.{key}"
    if isinstance(spec, list):
        if not spec:
            raise ProblemError(f"{where}: expected a non-empty list")
        return _Axis(values=spec)
    if isinstance(spec, dict):
        unknown = [k for k in spec if k not in ("start", "stop", "num", "step")]
        if unknown:
            raise ProblemError(f"{where}.{excerpt(unknown[0])}: unknown key (expected start, stop, num or step)")
        for name in ("start", "stop"):
            if name not in spec:
                raise ProblemError(f"{where}.{name}: missing required key")
        start, stop = _finite_number(where, "start", spec["start"]), _finite_number(where, "stop", spec["stop"])
        if ("num" in spec) == ("step" in spec):
            raise ProblemError(f"{where}: give exactly one of num or step")
        if "num" in spec:
            num = spec["num"]
            if not isinstance(num, int) or isinstance(num, bool) or num < 1:
                raise ProblemError(f"{where}.num: expected a whole number >= 1, got {excerpt(num)}")
            if num > max_points:
                raise ProblemError(f"{where}.num: {num:,} points is over the limit of {max_points:,}")
            step = (stop - start) / (num - 1) if num > 1 else 0.0
            return _Axis(start=start, step=step, count=num, stop=stop, linspace=True)
        step = spec["step"]
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not math.isfinite(step) or step <= 0:
            raise ProblemError(f"{where}.step: expected a finite number > 0, got {excerpt(step)}")
        span = (stop - start) / step + 1e-9
        if span < 0:
            raise ProblemError(f"{where}: empty range: stop {stop:g} is below start {start:g}")
        if not math.isfinite(span) or span + 1 > max_points:
            size = f"{math.floor(span) + 1:,}" if math.isfinite(span) else "too many"
            raise ProblemError(f"{where}.step: {size} points is over the limit of {max_points:,}")
        return _Axis(start=start, step=float(step), count=int(math.floor(span)) + 1)
    raise ProblemError(f"{where}: expected a list of values or a range {{start, stop, num}}")


def _values(source, key, spec, max_points: int = MAX_POINTS) -> list:
    axis = _axis(source, key, spec, max_points)
    return [axis[i] for i in range(len(axis))]


def _check_key(source, section, key):
    if not isinstance(key, str) or not _DOTTED.match(key):
        raise ProblemError(
            f"{source}: sweep.{section}: {excerpt(key)} is not a dotted key like goal.xy[0] or transcription.intervals"
        )


def set_dotted(data: dict, key: str, value, source: str = "<sweep>", where: str | None = None) -> None:
    """Set ``key`` (``a.b[1].c``) in nested ``data``, creating mappings on the way.
    ``where``: the key as an error names it (default ``sweep.KEY``; the sweep
    says ``sweep.grid.KEY`` or ``sweep.zip.KEY``)."""
    if not isinstance(key, str):
        raise ProblemError(f"{source}: sweep: {excerpt(key)} is not a dotted key")
    where = where or f"sweep.{key}"
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts):
        match = _INDEX.match(part)
        if not match:
            raise ProblemError(f"{source}: {where}: not a dotted key")
        name, index = match["key"], match["index"]
        last = depth == len(parts) - 1
        if not isinstance(node, dict):
            raise ProblemError(f"{source}: {where}: {'.'.join(parts[:depth])} is not a mapping in the base problem")
        if index is None:
            if last:
                node[name] = value
            else:
                node = node.setdefault(name, {})
                if not isinstance(node, dict):
                    raise ProblemError(f"{source}: {where}: {'.'.join(parts[:depth + 1])} is not a mapping in the base problem")
        else:
            seq = node.get(name)
            if not isinstance(seq, list) or int(index) >= len(seq):
                path = ".".join(parts[:depth] + [name])
                close = _closest(name, [k for k in node if isinstance(k, str) and isinstance(node[k], list)], cutoff=0.5)
                hint = f" (did you mean {'.'.join(parts[:depth] + [close])}?)" if name not in node and close else ""
                raise ProblemError(f"{source}: {where}: the base problem has no {path}[{index}]{hint}")
            if last:
                seq[int(index)] = value
            else:
                node = seq[int(index)]


def _key_label(key: str) -> str:
    """``goal.xy[0]`` -> ``goal.xy.0``: brackets are awkward in folder names."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


def _label(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return ",".join(_label(v) for v in value)
    if isinstance(value, dict):
        return ",".join(f"{_label(k)}={_label(v)}" for k, v in value.items())
    if isinstance(value, (str, int)):
        return str(value) if not isinstance(value, int) or value.bit_length() < 200 else excerpt(value)
    return excerpt(value)


@dataclass(frozen=True)
class Sweep:
    """A sweep file, checked and sized but not expanded."""

    source: str
    base: dict
    base_name: str
    axes: tuple  # ((keys, [_Axis per key]) per grid key or zip group)
    size: int

    @property
    def keys(self) -> list[str]:
        return [k for keys, _ in self.axes for k in keys]


def parse_sweep(path, data: dict, max_points: int = MAX_POINTS) -> Sweep:
    """Check a sweep file's ``data`` (already parsed YAML) and count its points;
    raises :class:`ProblemError` (one line) for a bad or oversized sweep."""
    source = display_path(path)
    spec = data["sweep"]
    if set(data) != {"sweep"}:
        extra = sorted(map(str, set(data) - {"sweep"}))[0]
        raise ProblemError(f"{source}: {excerpt(extra)[1:-1] if not extra.isidentifier() else extra}: unknown key beside sweep")
    if not isinstance(spec, dict):
        raise ProblemError(f"{source}: sweep: expected a mapping")
    known = ("base", "grid", "zip", "name")
    unknown = [k for k in spec if k not in known]
    if unknown:
        key = unknown[0]
        close = _closest(key, known, cutoff=0.6) if isinstance(key, str) else None
        shown = key if isinstance(key, str) and key.isidentifier() else excerpt(key)
        raise ProblemError(f"{source}: sweep.{shown}: unknown key ({f'did you mean {close}? ' if close else ''}expected base, grid, zip, name)")
    if "base" not in spec:
        raise ProblemError(f"{source}: sweep.base: missing required key")
    base = spec["base"]
    base_name = spec.get("name")
    if base_name is not None and not isinstance(base_name, str):
        raise ProblemError(f"{source}: sweep.name: expected a string, got {excerpt(base_name)}")
    if isinstance(base, str):
        base_path = Path(path).parent / base
        try:
            base = read_yaml(base_path, display_path(base_path))
        except ProblemError as error:
            raise ProblemError(f"{source}: sweep.base: {error}") from None
        base_name = base_name or (base.get("name") if isinstance(base, dict) else None) or base_path.stem
    if not isinstance(base, dict):
        raise ProblemError(f"{source}: sweep.base: expected a problem (a mapping) or a path to one")
    if is_sweep(base):
        raise ProblemError(f"{source}: sweep.base: the base is itself a sweep file")
    base_name = base_name or base.get("name") or Path(path).stem
    if not isinstance(base_name, str):
        raise ProblemError(f"{source}: sweep.base: name: expected a string, got {excerpt(base_name)}")
    grid = spec.get("grid") or {}
    zipped = spec.get("zip") or {}
    if not isinstance(grid, dict) or not isinstance(zipped, dict):
        raise ProblemError(f"{source}: sweep.grid and sweep.zip must be mappings of key: values")
    if not grid and not zipped:
        raise ProblemError(f"{source}: sweep: give a grid or a zip")
    axes = []
    for key, values in grid.items():
        _check_key(source, "grid", key)
        axes.append(((key,), (_axis(source, f"grid.{key}", values, max_points),)))
    if zipped:
        for key in zipped:
            _check_key(source, "zip", key)
            if key in grid:
                raise ProblemError(f"{source}: sweep.zip.{key}: already swept in sweep.grid")
        columns = {k: _axis(source, f"zip.{k}", s, max_points) for k, s in zipped.items()}
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1:
            raise ProblemError(f"{source}: sweep.zip: all lists must have the same length, got {sorted(lengths)}")
        axes.append((tuple(columns), tuple(columns.values())))
    size = 1
    for _, group in axes:
        size *= len(group[0])
        if size > max_points:  # stop multiplying: the product of many axes is astronomically large
            break
    if size > max_points:
        shape = " x ".join(f"{len(group[0]):,}" for _, group in axes)
        raise ProblemError(
            f"{source}: sweep: {shape} points is over the limit of {max_points:,} (split the sweep, or raise the limit with --max-problems)"
        )
    swept = [(key, axis[0]) for keys, group in axes for key, axis in zip(keys, group)]
    for key, value in swept[:MAX_NAME_CHECKS]:
        _check_name(source, "grid" if key in grid else "zip", key, base, value)
    return Sweep(source, base, base_name, tuple(axes), size)


#: swept keys whose names are checked against the format when the sweep is read
#: (each a copy of the base and a parse: 26 s for 6,000 keys over a 12,000-value
#: base); a later key the format does not know is said by each point instead
MAX_NAME_CHECKS = 32


def _check_name(source, section, key, base: dict, value) -> None:
    """A swept key the problem format does not know is the sweep's error, said
    once (every point would fail on it alike): ``key`` set to its first
    ``value`` in the base, the point parsed, and an unknown-key error for it raised
    as ``sweep.<section>.<key>``. (Each key alone: the first point as a whole
    may fail for another reason, such as a goal out of reach.)"""
    data = copy.deepcopy(base)
    # Where the key cannot be set in the base (no such list, or not a mapping), no point can: said once, here.
    set_dotted(data, key, value, source, f"sweep.{section}.{key}")
    try:
        parse_problem(data, source="<probe>", default_name="probe")
    except ProblemError as error:
        said = f"<probe>: {key}: unknown key"
        if str(error).startswith(said):
            raise ProblemError(f"{source}: sweep.{section}.{key}: unknown key{str(error)[len(said):]}") from None


def _point_name(base_name, values) -> str:
    name = "__".join([str(base_name)] + [f"{_key_label(k)}={_label(v)}" for k, v in values])
    return re.sub(r"[^A-Za-z0-9_.,=+-]", "_", name)


def iter_points(sweep: Sweep):
    """The sweep's points, one at a time, in grid order."""
    ranges = [range(len(group[0])) for _, group in sweep.axes]
    for indices in itertools.product(*ranges):
        values = tuple(
            (key, axis[i]) for (keys, group), i in zip(sweep.axes, indices) for key, axis in zip(keys, group)
        )
        name = _point_name(sweep.base_name, values)
        label = f"{sweep.source}[{name}]"
        size = len(name.encode())
        if size > MAX_NAME_BYTES:  # a folder name: keep the row, named short and stable
            digest = hashlib.sha256(name.encode()).hexdigest()[:12]
            short = f"{name[:MAX_NAME_BYTES - 40]}__{digest}"
            yield Point(short, f"{sweep.source}[{short}]", values, None,
                        f"{sweep.source}[{short}]: name: the point's name is {size} bytes, over the limit of {MAX_NAME_BYTES}; "
                        "shorten sweep.name or the swept values")
            continue
        data_point = copy.deepcopy(sweep.base)
        data_point["name"] = name
        try:
            for key, value in values:
                set_dotted(data_point, key, value, sweep.source)
            problem = parse_problem(data_point, source=label, default_name=name)
            yield Point(name, label, values, problem)
        except ProblemError as error:
            outside = isinstance(error.__context__, UnreachableError)  # expected in a goal grid
            yield Point(name, label, values, None, str(error), unreachable=outside)


def expand(path, data: dict, max_points: int = MAX_POINTS) -> list[Point]:
    """The points of a sweep file's ``data`` (already parsed YAML), as a list."""
    return list(iter_points(parse_sweep(path, data, max_points)))


def load_points(path, max_points: int = MAX_POINTS) -> list[Point]:
    """A problem file as one point, or a sweep file as its points."""
    points = []
    for item in open_path(path, max_points):
        points.extend(iter_points(item) if isinstance(item, Sweep) else [item])
    return points


def open_path(path, max_points: int = MAX_POINTS) -> list:
    """A file as a list of one :class:`Sweep` (sized, not expanded) or one
    :class:`Point` (a problem, or the input error that stopped it)."""
    source = display_path(path) if str(path) else repr("")
    try:
        data = read_yaml(path, source)
    except ProblemError as error:
        return [Point(_stem(Path(path)), source, (), None, str(error))]
    path = Path(path)
    if is_sweep(data):
        try:
            return [parse_sweep(path, data, max_points)]
        except ProblemError as error:
            return [Point(_stem(path), source, (), None, str(error))]
    try:
        problem = parse_problem(data, source, default_name=path.stem)
        return [Point(problem.name, source, (), problem)]
    except ProblemError as error:
        return [Point(_stem(path), source, (), None, str(error))]


def _stem(path: Path) -> str:
    """A row name for a file that gave no problem: its stem, made printable and short."""
    from .problem import folder_name

    name = folder_name(path.stem) or "unnamed"
    return name if len(name.encode()) <= MAX_NAME_BYTES else name[: MAX_NAME_BYTES // 4]
