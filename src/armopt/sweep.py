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
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import ProblemError, UnreachableError
from .problem import Problem, parse_problem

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


def _values(source, key, spec) -> list:
    where = f"{source}: sweep.{key}"
    if isinstance(spec, list):
        if not spec:
            raise ProblemError(f"{where}: expected a non-empty list")
        return spec
    if isinstance(spec, dict):
        unknown = set(spec) - {"start", "stop", "num", "step"}
        if unknown:
            raise ProblemError(f"{where}.{sorted(unknown)[0]}: unknown key (expected start, stop, num or step)")
        try:
            start, stop = float(spec["start"]), float(spec["stop"])
        except KeyError as missing:
            raise ProblemError(f"{where}.{missing.args[0]}: missing required key") from None
        except (TypeError, ValueError):
            raise ProblemError(f"{where}: start and stop must be numbers") from None
        if ("num" in spec) == ("step" in spec):
            raise ProblemError(f"{where}: give exactly one of num or step")
        if "num" in spec:
            num = spec["num"]
            if not isinstance(num, int) or isinstance(num, bool) or num < 1:
                raise ProblemError(f"{where}.num: expected a whole number >= 1, got {num!r}")
            return [float(v) for v in np.linspace(start, stop, num)]
        step = spec["step"]
        if not isinstance(step, (int, float)) or isinstance(step, bool) or step <= 0 or not math.isfinite(step):
            raise ProblemError(f"{where}.step: expected a number > 0, got {step!r}")
        count = int(math.floor((stop - start) / step + 1e-9)) + 1
        return [float(start + i * step) for i in range(max(count, 0))]
    raise ProblemError(f"{where}: expected a list of values or a range {{start, stop, num}}")


def set_dotted(data: dict, key: str, value, source: str = "<sweep>") -> None:
    """Set ``key`` (``a.b[1].c``) in nested ``data``, creating mappings on the way."""
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts):
        match = _INDEX.match(part)
        if not match:
            raise ProblemError(f"{source}: sweep.{key}: not a dotted key")
        name, index = match["key"], match["index"]
        last = depth == len(parts) - 1
        if index is None:
            if last:
                node[name] = value
            else:
                node = node.setdefault(name, {})
                if not isinstance(node, dict):
                    raise ProblemError(f"{source}: sweep.{key}: {name} is not a mapping in the base problem")
        else:
            seq = node.get(name)
            if not isinstance(seq, list) or int(index) >= len(seq):
                raise ProblemError(f"{source}: sweep.{key}: the base problem has no {name}[{index}]")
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
    return str(value)


def expand(path, data: dict) -> list[Point]:
    """The points of a sweep file's ``data`` (already parsed YAML)."""
    source = str(path)
    spec = data["sweep"]
    if set(data) != {"sweep"}:
        extra = sorted(set(data) - {"sweep"})[0]
        raise ProblemError(f"{source}: {extra}: unknown key beside sweep")
    if not isinstance(spec, dict):
        raise ProblemError(f"{source}: sweep: expected a mapping")
    unknown = set(spec) - {"base", "grid", "zip", "name"}
    if unknown:
        raise ProblemError(f"{source}: sweep.{sorted(unknown)[0]}: unknown key (expected base, grid, zip, name)")
    if "base" not in spec:
        raise ProblemError(f"{source}: sweep.base: missing required key")
    base = spec["base"]
    base_name = spec.get("name")
    if isinstance(base, str):
        base_path = (Path(path).parent / base).resolve()
        try:
            base = yaml.safe_load(base_path.read_text())
        except FileNotFoundError:
            raise ProblemError(f"{source}: sweep.base: no such file {base}") from None
        except yaml.YAMLError:
            raise ProblemError(f"{source}: sweep.base: {base} is not valid YAML") from None
        base_name = base_name or (base.get("name") if isinstance(base, dict) else None) or base_path.stem
    if not isinstance(base, dict):
        raise ProblemError(f"{source}: sweep.base: expected a problem (a mapping) or a path to one")
    base_name = base_name or base.get("name") or Path(path).stem
    grid = spec.get("grid") or {}
    zipped = spec.get("zip") or {}
    if not isinstance(grid, dict) or not isinstance(zipped, dict):
        raise ProblemError(f"{source}: sweep.grid and sweep.zip must be mappings of key: values")
    if not grid and not zipped:
        raise ProblemError(f"{source}: sweep: give a grid or a zip")
    axes = [[((k, v),) for v in _values(source, f"grid.{k}", s)] for k, s in grid.items()]
    if zipped:
        columns = {k: _values(source, f"zip.{k}", s) for k, s in zipped.items()}
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1:
            raise ProblemError(f"{source}: sweep.zip: all lists must have the same length, got {sorted(lengths)}")
        axes.append([tuple((k, columns[k][i]) for k in columns) for i in range(lengths.pop())])
    points = []
    for combination in itertools.product(*axes):
        values = tuple(pair for group in combination for pair in group)
        name = "__".join([str(base_name)] + [f"{_key_label(k)}={_label(v)}" for k, v in values])
        name = re.sub(r"[^A-Za-z0-9_.,=+-]", "_", name)
        data_point = copy.deepcopy(base)
        data_point["name"] = name
        label = f"{source}[{name}]"
        try:
            for key, value in values:
                set_dotted(data_point, key, value, source)
            problem = parse_problem(data_point, source=label, default_name=name)
            points.append(Point(name, label, values, problem))
        except ProblemError as error:
            outside = isinstance(error.__context__, UnreachableError)
            points.append(Point(name, label, values, None, str(error), unreachable=outside))
    return points


def load_points(path) -> list[Point]:
    """A problem file as one point, or a sweep file as its points."""
    from .problem import load_problem

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        data = None  # load_problem gives the precise message
    if is_sweep(data):
        try:
            return expand(path, data)
        except ProblemError as error:
            return [Point(path.stem, str(path), (), None, str(error))]
    try:
        problem = load_problem(path)
        return [Point(problem.name, str(path), (), problem)]
    except ProblemError as error:
        return [Point(path.stem, str(path), (), None, str(error))]

