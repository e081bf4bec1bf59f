"""What a newcomer reads and runs: the format's docs against the loader, `check`, `init`,
the README's Python, the bare command, exports."""

import copy
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from armopt import ProblemError, schema
from armopt.problem import parse_problem

from conftest import ROOT

BASE = {
    "arm": {"lengths": [1.0, 1.0], "masses": [1.0, 1.0]},
    "start": {"xy": [1.2, -0.6]},
    "goal": {"xy": [-0.4, 1.3]},
    "duration": 1.0,
}


def _set(doc: dict, path: str, value) -> None:
    """Set dotted ``path`` in ``doc``; ``[]`` is the first item of a list; value None removes."""
    parts = path.split(".")
    node = doc
    for part in parts[:-1]:
        if part.endswith("[]"):
            node = node[part[:-2]][0]
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise AssertionError(f"{path}: {part} is not a mapping")
    if value is None:
        node.pop(parts[-1], None)
    else:
        node[parts[-1]] = copy.deepcopy(value)


def _with_parents(key: schema.Key, kind: str | None = None) -> dict:
    """The basic reach with ``key`` set to its example, its list parents made of the
    required siblings' examples (of a kind ``key`` goes with)."""
    doc = copy.deepcopy(BASE)
    for name, value in key.context:
        _set(doc, name, value)
    if "[]" in key.path:
        list_path, _, _ = key.path.partition("[]")
        item_parent = list_path + "[]"
        kind = kind or (key.only[0] if key.only else None)
        item = {}
        chooser = schema.discriminator(item_parent)
        for sibling in schema.children(item_parent, kind):
            if sibling.required:
                item[sibling.name] = sibling.example
        if kind is not None and chooser is not None:
            item[chooser.name] = kind
        _set(doc, list_path, [item])
    elif key.parent and key.parent in schema.BY_PATH and schema.BY_PATH[key.parent].type == "mapping":
        for sibling in schema.children(key.parent):
            if sibling.required:
                _set(doc, sibling.path, sibling.example)
    _set(doc, key.path, key.example)
    return doc


@pytest.mark.parametrize("key", schema.KEYS, ids=lambda k: k.path)
def test_the_loader_accepts_every_key_of_the_schema_with_its_example(key):
    if key.example is None:  # a section: its keys are checked one by one
        assert key.type in ("mapping",), key.path
        return
    parse_problem(_with_parents(key), source="<schema>")


def _keys_named_in_the_unknown_key_error(doc, where) -> set:
    with pytest.raises(ProblemError) as caught:
        parse_problem(doc, source="<schema>")
    message = str(caught.value)
    bogus = f"{where}.zz_not_a_key" if where else "zz_not_a_key"
    assert f": {bogus}: unknown key" in message, message
    listed = re.search(r"expected one of:? ([^)]*)", message)
    assert listed, message
    return {name.strip() for name in listed.group(1).split(",")}


@pytest.mark.parametrize("parent, kind", schema.mappings(), ids=lambda v: str(v))
def test_the_loader_accepts_no_key_that_the_schema_lacks(parent, kind):
    """Each mapping's unknown-key error lists what the loader accepts there: it must be
    the schema's keys. A key added to the loader but not to schema.KEYS fails here."""
    expected = {k.name for k in schema.children(parent, kind)}
    if parent == "":
        doc, where = copy.deepcopy(BASE), ""
    else:
        chooser = schema.discriminator(parent) if parent.endswith("[]") else None
        key = next(k for k in schema.children(parent, kind) if k.example is not None and k is not chooser)
        doc = _with_parents(key, kind)
        where = parent.replace("[]", "[0]")
    _set(doc, (parent + "." if parent else "") + "zz_not_a_key", 1)
    assert _keys_named_in_the_unknown_key_error(doc, where) == expected


_NUMBER = r"(-?[0-9.]+(?:e[-+]?[0-9]+)?)"
_BOUND_TEXT = re.compile(rf"must (?:lie in \[{_NUMBER}, {_NUMBER}\]|be (<=|>=|<|>) {_NUMBER})")


def _enforced_bounds(key: schema.Key) -> dict:
    """The fixed bounds the loader states when ``key`` (in the basic reach, with its
    parents) is far out of range: {"min": (value, exclusive), "max": value}, each
    side present only if some probe's error names a number for it (a bound that
    depends on another key, such as the reach or the duration, names none)."""
    integer = key.type == "integer"
    probes = (10**12, -(10**12), 0) if integer else (1e12, -1e12, 1e-12)
    pair = isinstance(key.example, list)
    where = key.path.replace("[]", "[0]")
    found: dict = {}
    for value in probes:
        doc = _with_parents(key)
        _set(doc, key.path, [[value, value], [value, value]] if key.type == "pair-of-pairs" else [value, value] if pair else value)
        try:
            parse_problem(doc, source="<schema>")
            continue
        except ProblemError as error:
            message = str(error)
        if not re.search(rf"{re.escape(where)}(\[0\])*: must", message):
            continue  # another key's check (the reach, an obstacle over the base)
        m = _BOUND_TEXT.search(message)
        if m is None:
            continue
        low, high, op, bound = m.groups()
        sides = {"min": (float(low), False), "max": float(high)} if low is not None else (
            {"max": float(bound)} if op in ("<=", "<") else {"min": (float(bound), op == ">")})
        for side, got in sides.items():
            if side == "max":
                found["max"] = min(found.get("max", np.inf), got)
            elif "min" not in found or got[0] > found["min"][0]:
                found["min"] = got
    return found


@pytest.mark.parametrize("key", [k for k in schema.KEYS if k.type in ("number", "integer", "pair", "pair-of-pairs", "number-or-pair", "number-or-mapping") and k.example is not None],
                         ids=lambda k: k.path)
def test_the_schema_states_the_bounds_the_loader_enforces(key):
    """docs/problem-format.md and the JSON Schema say what the loader rejects: the
    fixed bounds its errors name for a value far out of range are the schema's."""
    enforced = _enforced_bounds(key)
    stated_min = None if key.minimum is None else (float(key.minimum), bool(key.exclusive))
    got_min = enforced.get("min")
    assert (got_min is None) == (stated_min is None), (key.path, enforced, stated_min)
    if got_min is not None:
        assert got_min[1] == stated_min[1] and math.isclose(got_min[0], stated_min[0], rel_tol=1e-12), (key.path, enforced, stated_min)
    got_max = enforced.get("max")
    assert (got_max is None) == (key.maximum is None), (key.path, enforced, key.maximum)
    if got_max is not None:
        assert math.isclose(got_max, float(key.maximum), rel_tol=1e-12), (key.path, enforced, key.maximum)


def test_the_generated_docs_and_json_schema_are_up_to_date():
    text = (ROOT / "docs" / "problem-format.md").read_text()
    assert schema.update_markdown(text) == text, "run: python -m armopt.schema --write"
    assert (ROOT / "docs" / "problem.schema.json").read_text() == schema.json_text(), "run: python -m armopt.schema --write"


def _json_schema_accepts(instance, node) -> bool:
    """A small validator for the JSON Schema subset that schema.json_schema() uses."""
    if "oneOf" in node and "type" not in node and "properties" not in node:
        return sum(_json_schema_accepts(instance, n) for n in node["oneOf"]) == 1
    if "anyOf" in node:
        return any(_json_schema_accepts(instance, n) for n in node["anyOf"])
    if "const" in node:
        return instance == node["const"]
    if "enum" in node:
        return instance in node["enum"]
    kind = node.get("type")
    if kind == "object":
        if not isinstance(instance, dict):
            return False
        properties = node["properties"]
        if any(k not in properties for k in instance) or any(k not in instance for k in node.get("required", [])):
            return False
        if "oneOf" in node and sum(all(r in instance for r in n["required"]) for n in node["oneOf"]) != 1:
            return False
        return all(_json_schema_accepts(v, properties[k]) for k, v in instance.items())
    if kind == "array":
        if not isinstance(instance, list) or not node.get("minItems", 0) <= len(instance) <= node.get("maxItems", 10**9):
            return False
        return all(_json_schema_accepts(v, node["items"]) for v in instance)
    if kind in ("number", "integer"):
        if isinstance(instance, bool) or not isinstance(instance, (int, float)):
            return False
        if kind == "integer" and not float(instance).is_integer():
            return False
        return (instance > node.get("exclusiveMinimum", -np.inf) and instance >= node.get("minimum", -np.inf)
                and instance <= node.get("maximum", np.inf))
    if kind == "boolean":
        return isinstance(instance, bool)
    if kind == "string":
        return isinstance(instance, str) and len(instance) >= node.get("minLength", 0)
    raise AssertionError(f"unexpected schema node {node}")


def test_the_json_schema_accepts_every_bundled_problem_and_rejects_a_typo():
    import yaml

    tree = json.loads((ROOT / "docs" / "problem.schema.json").read_text())
    for path in sorted((ROOT / "problems").glob("*.yaml")):
        assert _json_schema_accepts(yaml.safe_load(path.read_text()), tree), path.name
    assert not _json_schema_accepts(dict(BASE, durration=1.0), tree)
    assert not _json_schema_accepts(dict(BASE, start={"xy": [1, 0], "q": [0, 0]}), tree)


def test_every_bundled_problem_uses_only_documented_keys():
    import yaml

    documented = {k.path for k in schema.KEYS}

    def walk(node, prefix):
        if isinstance(node, dict):
            for name, value in node.items():
                path = f"{prefix}.{name}" if prefix else name
                yield path
                if not (path == "duration" and not isinstance(value, dict)):
                    yield from walk(value, path)
        elif isinstance(node, list) and node and isinstance(node[0], dict):
            for item in node:
                yield from walk(item, prefix + "[]")

    for path in sorted((ROOT / "problems").glob("*.yaml")):
        used = set(walk(yaml.safe_load(path.read_text()), ""))
        assert used <= documented, (path.name, used - documented)


# ---------------------------------------------------------------------- the command line
def armopt(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "armopt", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def test_init_writes_a_template_that_check_accepts_and_check_names_errors(tmp_path):
    result = armopt("init", "my_reach", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    written = tmp_path / "my_reach.yaml"
    assert written.exists() and "# " in written.read_text()
    assert armopt("init", "my_reach", cwd=tmp_path).returncode == 2  # never overwrites
    bad = tmp_path / "bad.yaml"
    bad.write_text(written.read_text().replace("gravity: 9.81", "gravity: -1"))
    result = armopt("check", written, bad, *sorted((ROOT / "problems").glob("*.yaml")), cwd=tmp_path)
    assert result.returncode == 2
    assert "bad.yaml: arm.gravity: must be >= 0" in result.stderr
    assert result.stderr.count("\n") == 1, result.stderr  # one line, no traceback
    assert "my_reach.yaml: ok" in result.stdout and "reach.yaml: ok" in result.stdout
    assert armopt("check", written).returncode == 0


def test_the_bare_command_prints_its_usage_and_exits_2():
    result = armopt()
    assert result.returncode == 2
    assert "usage: armopt" in result.stderr and "solve" in result.stderr


# ---------------------------------------------------------------------- the README
def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_readmes_python_runs(monkeypatch):
    blocks = _python_blocks((ROOT / "README.md").read_text())
    assert blocks, "the README has no ```python block"
    monkeypatch.chdir(ROOT)  # the snippets name files as a reader in the clone would
    namespace = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["plan"].success and len(namespace["results"]) == 4


def test_every_solver_status_word_is_documented():
    # summary.json's solver_status and each start's status are armopt's words
    # for how the solver ended: docs/accuracy.md lists them all.
    from armopt import run

    words = set(run.IPOPT_STATUS.values()) | set(run.UNIFIED_STATUS.values()) | {s for _, s in run.FATROP_FLAGS.values()}
    words |= {"error", "time-limit", "invalid-number"}  # a solver that throws, a stopped start, a non-finite iterate
    text = (ROOT / "docs" / "accuracy.md").read_text()
    listed = set(re.findall(r"`([a-z-]+)`", text))
    assert words <= listed, sorted(words - listed)
