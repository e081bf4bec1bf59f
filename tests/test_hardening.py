"""Hardening (issue 14): nothing hangs, nothing is lost, no input can take the machine down.

Each test reproduces one defect of the fuzzing pass. Anything that could hang or
eat memory runs in a subprocess with a wall-time ``timeout`` and an address-space
cap (``resource.setrlimit``), so a regression fails the test instead of the machine.
"""

import csv
import errno
import json
import math
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import armopt
from armopt import ProblemError
from armopt.batch import Options, collect, gather, lock_folder, run_batch
from armopt.errors import BatchError, excerpt
from armopt.problem import MAX_NAME_BYTES, as_problem, parse_problem
from armopt.sweep import expand, load_points

from conftest import ROOT, children, kill_and_find_orphans, still_running

MEMORY_CAP = 2 * 1024**3  # [bytes] address space of each capped subprocess

BASE = {
    "arm": {"lengths": [1.0, 1.0], "masses": [1.0, 1.0]},
    "start": {"xy": [1.2, -0.6]},
    "goal": {"xy": [-0.4, 1.3]},
    "duration": 1.0,
    "transcription": {"intervals": 8, "solver": "ipopt"},
    "search": {"mode": "local"},  # one local solve: these tests are about the plumbing around it
}


def _cap_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def run_capped(*args, timeout=60, cwd=None, env=None):
    """``python -m armopt ARGS`` with a wall-time and a memory cap."""
    return subprocess.run(
        [sys.executable, "-m", "armopt", *map(str, args)], capture_output=True, text=True, timeout=timeout,
        preexec_fn=_cap_memory, cwd=cwd, env=env,
    )


def python_capped(code, timeout=60):
    """Run ``code`` in a fresh interpreter with a wall-time and a memory cap."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=_cap_memory)


def write_yaml(path, data):
    path.write_text(yaml.safe_dump(data))
    return path


def rows_of(folder):
    with (Path(folder) / "batch.csv").open() as stream:
        return {r["name"]: r for r in csv.DictReader(stream)}


def one_error_line(result):
    """The stderr of a run that must fail with exactly one clean line."""
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr[-2000:]
    return lines[0]


# ---------------------------------------------------------------------- 1. a batch never hangs
def test_1_a_batch_goes_on_past_a_solve_that_never_returns(tmp_path, monkeypatch):
    """The worker guard, independent of any solver: a solve stuck for good (here a
    sleep; a spinning fatrop is the same to the guard) is stopped at the time limit,
    recorded as time-limit, and the other problems are solved."""
    import armopt.planner

    real_solve = armopt.planner.solve

    def stuck(problem, **kwargs):
        if problem.duration.value == 1.0:
            time.sleep(10**6)
        return real_solve(problem, **kwargs)

    monkeypatch.setattr(armopt.planner, "solve", stuck)  # forked workers inherit it
    spec = {"sweep": {"base": BASE, "name": "h", "zip": {"duration": [1.0, 1.1, 1.2]}}}
    path = write_yaml(tmp_path / "h.yaml", spec)
    started = time.monotonic()
    result = run_batch([path], tmp_path / "out", jobs=2, options=Options(time_limit_s=2.0), progress=False, figures=False)
    assert time.monotonic() - started < 60
    rows = rows_of(tmp_path / "out")
    assert rows["h__duration=1"]["status"] == "time-limit" and "time limit of 2 s" in rows["h__duration=1"]["error"]
    assert rows["h__duration=1.1"]["status"] == rows["h__duration=1.2"]["status"] == "optimal"
    assert result.exit_code == 1


def test_5_a_worker_that_dies_mid_solve_is_a_row_and_gets_a_successor(tmp_path, monkeypatch):
    import armopt.planner

    real_solve = armopt.planner.solve

    def crash(problem, **kwargs):
        if problem.duration.value == 1.0:
            os.kill(os.getpid(), signal.SIGKILL)  # as the OOM killer would
        return real_solve(problem, **kwargs)

    monkeypatch.setattr(armopt.planner, "solve", crash)
    spec = {"sweep": {"base": BASE, "name": "k", "zip": {"duration": [1.0, 1.1, 1.2]}}}
    path = write_yaml(tmp_path / "k.yaml", spec)
    result = run_batch([path], tmp_path / "out", jobs=1, progress=False, figures=False)
    rows = rows_of(tmp_path / "out")
    assert rows["k__duration=1"]["status"] == "error" and "died (signal 9)" in rows["k__duration=1"]["error"]
    assert rows["k__duration=1.1"]["status"] == rows["k__duration=1.2"]["status"] == "optimal"
    assert result.exit_code == 1


def test_1_goal_in_degrees_and_a_huge_start_angle_do_not_hang_a_batch(tmp_path):
    """The issue's reproduction: goal angles in degrees and start.q = [1e6, 0] in a
    batch, where auto picks fatrop, which spun for good. With the worker's guard
    (and, once on main, the solver's own bounds) the batch ends with a row for each."""
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    base = {k: v for k, v in BASE.items() if k not in ("transcription", "search")}  # as a user writes it
    write_yaml(inputs / "degrees.yaml", {**base, "goal": {"q": [90, 45]}})
    write_yaml(inputs / "huge.yaml", {**base, "start": {"q": [1e6, 0]}})
    write_yaml(inputs / "good.yaml", BASE)
    out = tmp_path / "out"
    started = time.monotonic()
    result = run_capped("batch", inputs, "--out", out, "-j", "2", "--time-limit", "10", "--no-progress", "--no-figures",
                        timeout=180)
    assert time.monotonic() - started < 120
    assert result.returncode in (0, 1), result.stderr[-2000:]  # solved or not: the defect was the hang
    assert "Traceback" not in result.stderr
    rows = rows_of(out)
    assert set(rows) == {"degrees", "huge", "good"}
    assert rows["good"]["status"] == "optimal"
    for name in ("degrees", "huge"):  # each has its answer or the reason it has none
        assert rows[name]["status"] not in ("", "input-error")
    counts = json.loads((out / "batch.json").read_text())["counts"]
    assert counts["solved"] + counts["failed"] == 3 and counts["input_error"] == 0


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "x"])
def test_1_the_time_limit_is_checked(tmp_path, value):
    # --out into tmp_path: were the check ever to pass, nothing is written into the repository's results/
    result = run_capped("batch", tmp_path, "--out", tmp_path / "out", "--time-limit", value, timeout=30)
    assert result.returncode == 2 and "--time-limit" in one_error_line(result)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- 2. one writer per folder
def test_2_a_second_batch_on_a_locked_folder_refuses_with_one_line(tmp_path):
    problem = write_yaml(tmp_path / "p.yaml", BASE)
    out = tmp_path / "out"
    out.mkdir()
    holder = lock_folder(out)  # as a running batch holds it
    try:
        result = run_capped("batch", problem, "--out", out, "--no-progress", timeout=60)
        line = one_error_line(result)
        assert result.returncode == 2
        assert "another armopt batch is writing to this folder" in line and f"pid {os.getpid()}" in line
        assert not (out / "batch.csv").exists()
    finally:
        os.close(holder)
    result = run_capped("batch", problem, "--out", out, "--no-progress", "-j", "1", timeout=120)  # free again
    assert result.returncode == 0, result.stderr
    assert rows_of(out)["p"]["status"] == "optimal"


def test_2_a_batch_started_beside_a_running_one_refuses_and_the_running_one_loses_nothing(tmp_path, monkeypatch):
    """A real batch holds the folder (its solves slowed, so it is surely still running)
    while a second one is started on the same --out from the command line."""
    import threading

    import armopt.planner

    real_solve = armopt.planner.solve

    def slow(problem, **kwargs):
        time.sleep(0.3)
        return real_solve(problem, **kwargs)

    monkeypatch.setattr(armopt.planner, "solve", slow)  # the running batch's forked workers inherit it
    spec = {"sweep": {"base": BASE, "name": "c", "grid": {"goal.xy[0]": {"start": -0.5, "stop": 0.5, "num": 12}}}}
    path = write_yaml(tmp_path / "c.yaml", spec)
    out = tmp_path / "out"
    results = []
    running = threading.Thread(target=lambda: results.append(run_batch([path], out, jobs=1, progress=False, figures=False)))
    running.start()
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not ((out / "batch.csv").exists() and len((out / "batch.csv").read_text().splitlines()) > 1):
            time.sleep(0.02)
        second = run_capped("batch", path, "--out", out, "-j", "1", "--no-progress", "--no-figures", timeout=120)
        still_running = running.is_alive()
    finally:
        running.join(timeout=120)
    assert still_running
    assert second.returncode == 2 and "another armopt batch is writing to this folder" in one_error_line(second)
    assert results and results[0].exit_code == 0
    rows = list(csv.DictReader((out / "batch.csv").open()))
    assert len(rows) == 12 and all(r["status"] == "optimal" for r in rows)
    assert len({r["name"] for r in rows}) == 12


# ---------------------------------------------------------------------- 3. aliases
BOMB = textwrap.dedent("""\
    a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
    b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
    c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
    d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
    e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
    f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
    g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
    h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]
    i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]
""")
GOOD_TEXT = "arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}\nstart: {xy: [1.2, -0.6]}\ngoal: {xy: [-0.4, 1.3]}\nduration: 1.0\n"


ALIASED = {
    "goal.elbow": GOOD_TEXT.replace("goal: {xy: [-0.4, 1.3]}", "goal: {xy: [-0.4, 1.3], elbow: *i}"),
    "arm.actuation": GOOD_TEXT.replace("arm: {lengths", "arm: {actuation: *i, lengths"),
    "transcription.jit": GOOD_TEXT + "transcription: {jit: *i}\n",
}


@pytest.mark.parametrize("where", sorted(ALIASED))
def test_3_a_yaml_alias_bomb_is_refused_at_once(tmp_path, where):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB + ALIASED[where])
    started = time.monotonic()
    result = run_capped("solve", path, "--out", tmp_path / "out", timeout=30)
    assert time.monotonic() - started < 30
    line = one_error_line(result)
    assert result.returncode == 2 and line.startswith(f"armopt: error: {path}: line 2, column ")
    assert "aliases (*a) are not allowed" in line and len(line) < 300


def test_3_an_alias_bomb_as_a_sweep_value_is_one_input_error(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(BOMB + "sweep: {base: {arm: 1}, grid: {goal.elbow: [*i]}}\n")
    started = time.monotonic()
    result = run_capped("batch", path, "--out", tmp_path / "out", "--no-progress", timeout=30)
    assert time.monotonic() - started < 30
    assert result.returncode == 2 and "aliases" in result.stderr and "Traceback" not in result.stderr
    assert rows_of(tmp_path / "out")["s"]["status"] == "input-error"


def test_3_a_huge_value_given_through_the_api_is_shown_as_a_short_excerpt():
    """The same bomb built in Python (shared references): the message holds an
    excerpt, so it is made at once and stays short."""
    code = """
        from armopt.problem import parse_problem
        from armopt import ProblemError
        level = ["lol"] * 9
        for _ in range(12):
            level = [level] * 9   # 9**13 strings if expanded
        data = {"arm": {"lengths": [1, 1], "masses": [1, 1]}, "start": {"xy": [1.2, -0.6]},
                "goal": {"xy": [-0.4, 1.3], "elbow": level}, "duration": 1.0}
        try:
            parse_problem(data, source="api")
        except ProblemError as error:
            print(str(error))
    """
    result = python_capped(code, timeout=30)
    assert result.returncode == 0, result.stderr[-2000:]
    line = result.stdout.strip()
    assert line.startswith("api: goal.elbow: expected one of positive, negative, got [[[...") and len(line) < 200


def test_3_excerpts_are_bounded():
    assert len(excerpt("x" * 10**6)) <= 60
    assert len(excerpt({i: list(range(1000)) for i in range(1000)})) <= 60
    assert excerpt(10**5000) == "an integer of about 5001 digits"
    assert excerpt(-(10**300)) == "an integer of 301 digits"


# ---------------------------------------------------------------------- 4. sizes
@pytest.mark.parametrize(
    "grid, message",
    [
        ({"duration": {"start": 0.5, "stop": 3.0, "step": 1e-9}}, "sweep.grid.duration.step: 2,500,000,001 points is over the limit of 100,000"),
        ({"goal.xy[0]": {"start": -1, "stop": 1, "num": 1000}, "goal.xy[1]": {"start": -1, "stop": 1, "num": 1000}},
         "1,000 x 1,000 points is over the limit of 100,000"),
        ({"duration": {"start": 0.5, "stop": 3.0, "num": 10**10}}, "sweep.grid.duration.num: 10,000,000,000 points is over the limit of 100,000"),
    ],
)
def test_4_an_oversized_sweep_is_refused_before_it_is_expanded(tmp_path, grid, message):
    path = write_yaml(tmp_path / "big.yaml", {"sweep": {"base": BASE, "grid": grid}})
    started = time.monotonic()
    result = run_capped("batch", path, "--out", tmp_path / "out", "--no-progress", timeout=60)
    assert time.monotonic() - started < 60
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert message in result.stderr and str(path) in result.stderr


def test_4_a_large_sweep_is_sized_without_expanding_it():
    """90,000 points: counted and the first one made at once, in a small memory cap."""
    code = f"""
        import time, yaml
        from pathlib import Path
        from armopt.batch import gather
        base = {BASE!r}
        spec = {{"sweep": {{"base": base, "grid": {{"goal.xy[0]": {{"start": -1, "stop": 1, "num": 300}},
                                                     "goal.xy[1]": {{"start": -1, "stop": 1, "num": 300}}}}}}}}
        Path("{'/tmp'}").joinpath("armopt_hardening_big_{os.getpid()}.yaml").write_text(yaml.safe_dump(spec))
        started = time.perf_counter()
        inputs = gather(["/tmp/armopt_hardening_big_{os.getpid()}.yaml"])
        first = next(inputs.points())
        print(inputs.total, first.name, time.perf_counter() - started)
    """
    try:
        result = python_capped(code, timeout=60)
    finally:
        Path(f"/tmp/armopt_hardening_big_{os.getpid()}.yaml").unlink(missing_ok=True)
    assert result.returncode == 0, result.stderr[-2000:]
    total, name, seconds = result.stdout.split()
    assert total == "90000" and name.endswith("goal.xy.0=-1__goal.xy.1=-1") and float(seconds) < 5


def test_4_max_problems_caps_a_sweep_and_a_batch(tmp_path):
    path = write_yaml(tmp_path / "s.yaml", {"sweep": {"base": BASE, "grid": {"duration": [1.0, 1.1, 1.2]}}})
    result = run_capped("batch", path, "--out", tmp_path / "out", "--max-problems", "2", "--no-progress", timeout=60)
    assert result.returncode == 2 and "sweep: 3 points is over the limit of 2" in result.stderr  # the sweep's row
    assert rows_of(tmp_path / "out")["s"]["status"] == "input-error"
    files = [write_yaml(tmp_path / f"p{i}.yaml", BASE) for i in range(3)]
    result = run_capped("batch", *files, "--out", tmp_path / "out2", "--max-problems", "2", timeout=60)
    assert result.returncode == 2 and "3 problems is over the limit of 2" in one_error_line(result)
    assert not (tmp_path / "out2" / "batch.csv").exists()


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"tracking": {"rate_hz": 1e9}}, "tracking.rate_hz: must be <= 100000"),
        ({"tracking": {"settle": 1e4}}, "tracking.settle: must be <= 60"),
        ({"duration": 1e5, "tracking": {}}, "duration: must be <= 600"),
        ({"duration": 500.0, "tracking": {"rate_hz": 10000}},
         "tracking.rate_hz: (duration 500 s + settle 0.5 s) x 10000 Hz = 5,005,000 control ticks is over the limit of 500,000"),
        ({"obstacles": [{"center": [5.0, 5.0], "radius": 0.1}] * 200_000}, "obstacles: 200,000 obstacles is over the limit of 100"),
        ({"tracking": {"controllers": [{"kind": "joint-pd"}] * 1000}}, "tracking.controllers: 1000 controllers is over the limit of 16"),
        ({"transcription": {"method": "radau", "intervals": 5000, "degree": 9}},
         "transcription.intervals: 5000 intervals x degree 9 = 45,000 collocation points is over the limit of 10,000"),
        ({"start": {"xy": [1.2, -0.6], "velocity": [1e300, 0.0]}}, "start.velocity[0]: must be <= 10000"),
        ({"cost": {"effort": 1e300}}, "cost.effort: must be <= 1e+09"),
        ({"obstacles": [{"center": [1e300, 0.0], "radius": 1.0}]}, "obstacles[0].center[0]: must be <= 10000"),
    ],
)
def test_4_sizes_that_cannot_fit_are_one_line(changes, message):
    with pytest.raises(ProblemError) as info:
        parse_problem({**BASE, **changes}, source="p.yaml")
    assert f"p.yaml: {message}" in str(info.value) and "\n" not in str(info.value)


def test_4_a_problem_file_too_large_to_be_one_is_refused_unread(tmp_path):
    path = tmp_path / "huge.yaml"
    path.write_text(GOOD_TEXT + "obstacles:\n" + "  - {center: [5.0, 5.0], radius: 0.1}\n" * 200_000)
    with pytest.raises(ProblemError, match="larger than the limit of 1,000,000 bytes"):
        armopt.load_problem(path)


@pytest.mark.parametrize(
    "text",
    ["a: [" + "0," * 499_000 + "0]\n", "obstacles:\n" + "  - {center: [5.0, 5.0], radius: 0.1}\n" * 26_000],
    ids=["a list of 500,000", "26,000 obstacles"],
)
def test_4_a_file_of_too_many_values_is_refused_at_once(tmp_path, text):
    """Half a million values in 1 MB took PyYAML about a minute to build; they are
    counted first, fast, and refused."""
    path = tmp_path / "many.yaml"
    path.write_text(text)
    started = time.monotonic()
    with pytest.raises(ProblemError, match="invalid YAML: more than 20,000 values"):
        armopt.load_problem(path)
    assert time.monotonic() - started < 5


def test_4_track_rate_and_long_durations_are_refused_before_solving(tmp_path):
    path = write_yaml(tmp_path / "long.yaml", {**BASE, "duration": 400.0})
    result = run_capped("track", path, "--rate", "5000", "--out", tmp_path / "out", timeout=60)
    line = one_error_line(result)
    assert result.returncode == 2 and "--rate" in line and "control ticks is over the limit" in line
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- 5. one bad item, one row
def test_5_bad_items_are_rows_and_the_rest_runs(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    write_yaml(inputs / "good.yaml", BASE)
    (inputs / "loop.yaml").symlink_to(inputs / "loop.yaml")  # a symlink loop
    (inputs / "sub").mkdir()
    (inputs / "sub" / "back").symlink_to(inputs, target_is_directory=True)  # a folder loop
    (inputs / "folder_base.yaml").write_text("sweep: {base: sub, grid: {duration: [1.0]}}\n")
    (inputs / "binary.bin").write_bytes(bytes(range(256)) * 8)
    (inputs / "binary_base.yaml").write_text("sweep: {base: binary.bin, grid: {duration: [1.0]}}\n")
    (inputs / "binary.yaml").write_bytes(b"\xff\xfe\x00\x01" * 100)
    write_yaml(inputs / "long.yaml", {"sweep": {"base": BASE, "name": "n" * 150, "grid": {"goal.elbow": ["positive" * 20]}}})
    write_yaml(inputs / "csv.yaml", dict(BASE, name="batch.csv"))
    write_yaml(inputs / "blocked.yaml", dict(BASE, duration=1.1))
    out = tmp_path / "out"
    out.mkdir()
    (out / "blocked").write_text("a file where the problem's folder should go")
    result = run_capped("batch", inputs, "--out", out, "-j", "2", "--no-progress", "--no-figures", timeout=180)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-3000:]
    rows = rows_of(out)
    assert rows["good"]["status"] == "optimal"
    expected = {
        "loop": "Too many levels of symbolic links",
        "folder_base": "sweep.base", "binary_base": "not UTF-8", "binary": "not UTF-8",
        "batch.csv": "reserved", "blocked": "cannot write",
    }
    for name, message in expected.items():
        assert rows[name]["status"] == "input-error" and message in rows[name]["error"], (name, rows[name])
    (long_row,) = [r for n, r in rows.items() if n.startswith("n" * 100)]
    assert long_row["status"] == "input-error" and "over the limit of 200" in long_row["error"]
    assert len(long_row["name"].encode()) <= MAX_NAME_BYTES
    assert len(rows) == 8


# ---------------------------------------------------------------------- 6. no tracebacks
DEEP = "a: " + "[" * 5000 + "]" * 5000 + "\n"


@pytest.mark.parametrize(
    "text, message",
    [
        (GOOD_TEXT.replace("duration: 1.0", "duration: 1e308"), "duration: must be <= 600, got 1e+308"),  # a number, as YAML 1.2 reads it
        (GOOD_TEXT.replace("duration: 1.0", "duration: 1.0e+308"), "duration: must be <= 600"),
        (GOOD_TEXT.replace("duration: 1.0", "duration: " + "9" * 400), "duration: expected a number of sensible size, got an integer of 400 digits"),
        (GOOD_TEXT.replace("start: {xy: [1.2, -0.6]}", "start: {q: [" + "9" * 400 + ", 0]}"), "start.q[0]: expected a number of sensible size"),
        # 1.0e+300 rad overflowed the guess into NaNs; 1.0e+16 spent 20 s on hopeless solves
        (GOOD_TEXT.replace("start: {xy: [1.2, -0.6]}", "start: {q: [1.0e+300, 0.0]}"), "start.q[0]: must be <= 1e+06"),
        (GOOD_TEXT.replace("goal: {xy: [-0.4, 1.3]}", "goal: {q: [0.0, -1.0e+16]}"), "goal.q[1]: must be >= -1e+06"),
        (GOOD_TEXT + "tracking: {seed: " + "9" * 5000 + "}\n", "invalid YAML"),
        (GOOD_TEXT + DEEP, "nested deeper than 32 levels"),
        (GOOD_TEXT + "x: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n", "nested deeper than 32 levels"),
    ],
    ids=["1e308", "1.0e+308", "400 digits", "400 digits in a pair", "a start angle of 1e300", "a goal angle of -1e16", "5000 digits",
         "deep lists", "deep maps"],
)
def test_6_extreme_numbers_and_nesting_are_one_line(tmp_path, text, message):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    result = run_capped("solve", path, "--out", tmp_path / "out", timeout=30)
    line = one_error_line(result)
    assert result.returncode == 2 and line.startswith(f"armopt: error: {path}: ")
    # libyaml's parser stops at 1000 levels with its own words, before armopt's count
    assert message in line or (message.startswith("nested") and "exceeded maximum nesting depth" in line), line


@pytest.mark.parametrize(
    "grid, message",
    [
        ({"goal.xy[0].foo": [1.0]}, "goal.xy[0] is not a mapping"),
        ({42: [1.0]}, "42 is not a dotted key"),
        ({"goal..xy": [1.0]}, "is not a dotted key"),
        ({"duration": {"start": 0.5, "stop": float("inf"), "num": 3}}, "sweep.grid.duration.stop: expected a finite number"),
        ({"duration": {"start": 0.5, "stop": float("inf"), "step": 0.1}}, "sweep.grid.duration.stop: expected a finite number"),
        ({"duration": {"start": 0.5, "stop": 1.0, "step": float("nan")}}, "sweep.grid.duration.step: expected a finite number > 0"),
        ({"duration": {"start": "a", "stop": 1.0, "num": 2}}, "sweep.grid.duration.start: expected a number"),
    ],
)
def test_6_bad_sweep_keys_and_ranges_are_one_input_error(tmp_path, grid, message):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"sweep": {"base": BASE, "grid": grid}}))
    points = load_points(path)
    errors = [p.error for p in points if p.problem is None]
    assert errors and all(message in e for e in errors), errors


def test_6_a_batch_of_bad_sweeps_is_one_row_each_and_no_traceback(tmp_path):
    grids = [{"goal.xy[0].foo": [1.0]}, {42: [1.0]}, {"duration": {"start": 0.5, "stop": float("inf"), "step": 0.1}},
             {"duration": {"start": 0.5, "stop": 1.0, "step": float("nan")}}]
    for i, grid in enumerate(grids):
        (tmp_path / f"s{i}.yaml").write_text(yaml.safe_dump({"sweep": {"base": BASE, "grid": grid}}))
    write_yaml(tmp_path / "good.yaml", BASE)
    result = run_capped("batch", tmp_path, "--out", tmp_path / "out", "--no-progress", "-j", "1", timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    rows = rows_of(tmp_path / "out")
    assert rows["good"]["status"] == "optimal"
    assert sum(r["status"] == "input-error" for r in rows.values()) == len(rows) - 1 >= len(grids)


@pytest.mark.parametrize("rate", ["inf", "-inf", "nan", "0", "-5", "1e9", "fast"])
def test_6_and_low_bad_rates_are_one_line_with_exit_code_2(tmp_path, rate):
    result = run_capped("track", ROOT / "problems" / "reach.yaml", "--rate", rate, "--out", tmp_path / "out", timeout=30)
    line = one_error_line(result)
    assert result.returncode == 2 and "argument --rate" in line
    assert not (tmp_path / "out").exists()


def test_6_a_file_name_that_is_not_utf8_is_solved_and_drawn(tmp_path):
    folder = os.fsencode(tmp_path)
    path = os.path.join(folder, b"r\xe9ach\xff.yaml")
    with open(path, "w") as stream:
        stream.write(GOOD_TEXT + "transcription: {intervals: 8}\n")
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "armopt", "solve", path, b"--out", os.fsencode(out)],
                            capture_output=True, text=True, timeout=120, preexec_fn=_cap_memory)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    (folder_out,) = out.iterdir()
    assert folder_out.name == "r_ach_" and (folder_out / "joints.png").stat().st_size > 1000
    assert json.loads((folder_out / "summary.json").read_text())["success"] is True


# ---------------------------------------------------------------------- 7. name collisions
def test_7_generated_names_never_collide_with_real_ones(tmp_path):
    for folder, name in (("a", "x"), ("b", "x"), ("c", "x__2"), ("d", "X")):
        (tmp_path / folder).mkdir()
        write_yaml(tmp_path / folder / "p.yaml", dict(BASE, name=name))
    names = [p.name for p in collect([tmp_path])]
    assert len(set(n.casefold() for n in names)) == 4
    assert names[:2] == ["x", "x__2"] and names[2] not in ("x", "x__2")
    out = tmp_path / "out"
    result = run_batch([tmp_path / n for n in "abcd"], out, jobs=1, progress=False, figures=False)
    assert result.exit_code == 0
    rows = rows_of(out)
    assert set(rows) == set(names)
    for name in names:  # each in its own folder, with its own answer
        assert json.loads((out / name / "summary.json").read_text())["name"] == name


def test_7_the_cli_solve_checks_generated_names_too(tmp_path):
    for folder, name in (("a", "x"), ("b", "x"), ("c", "x__2")):
        (tmp_path / folder).mkdir()
        write_yaml(tmp_path / folder / "p.yaml", dict(BASE, name=name))
    result = run_capped("solve", *(tmp_path / f / "p.yaml" for f in "abc"), "--out", tmp_path / "out", "--no-figures", timeout=120)
    assert result.returncode == 0, result.stderr
    assert len(list((tmp_path / "out").iterdir())) == 3


# ---------------------------------------------------------------------- 8. swept columns
def test_8_a_swept_duration_has_its_own_column_and_the_solved_one_stays(tmp_path):
    free = [{"free": True, "min": 0.5, "max": 2.0, "guess": g} for g in (0.8, 1.5)]
    base = dict(BASE, cost={"effort": 1.0, "time": 100.0})
    spec = {"sweep": {"base": base, "name": "d", "grid": {"duration": free}}}
    path = write_yaml(tmp_path / "d.yaml", spec)
    out = tmp_path / "out"
    run_batch([path], out, jobs=1, progress=False, figures=False)
    header = (out / "batch.csv").read_text().splitlines()[0].split(",")
    assert header.count("duration") == 1 and "sweep.duration" in header
    for row in csv.DictReader((out / "batch.csv").open()):
        assert 0.6 < float(row["duration"]) < 1.9  # the solved duration (inside its bounds), not the settings
        assert json.loads(row["sweep.duration"])["free"] is True
    assert json.loads((out / "batch.json").read_text())["swept_columns"] == {"duration": "sweep.duration"}


def test_8_the_bundled_duration_sweep_has_one_duration_column(tmp_path):
    inputs = expand(ROOT / "sweeps" / "durations.yaml", yaml.safe_load((ROOT / "sweeps" / "durations.yaml").read_text()))
    assert len(inputs) == 11
    data = yaml.safe_load((ROOT / "sweeps" / "durations.yaml").read_text())
    data["sweep"]["base"] = str(ROOT / "problems" / "reach.yaml")
    data["sweep"]["grid"]["duration"] = {"start": 0.8, "stop": 1.2, "num": 2}
    path = write_yaml(tmp_path / "durations.yaml", data)
    out = tmp_path / "out"
    result = run_batch([path], out, jobs=1, progress=False, figures=False)
    header = (out / "batch.csv").read_text().splitlines()[0].split(",")
    assert header.count("duration") == 1
    rows = list(csv.DictReader((out / "batch.csv").open()))
    assert [float(r["sweep.duration"]) for r in rows] == [0.8, 1.2] == [float(r["duration"]) for r in rows]
    assert result.exit_code == 0


# ---------------------------------------------------------------------- 9. physical ranges
@pytest.mark.parametrize(
    "arm, key",
    [
        ({"lengths": [1e155, 1.0]}, "arm.lengths[0]"),
        ({"lengths": [1.0, 1e-155]}, "arm.lengths[1]"),
        ({"lengths": [1e308, 1e308]}, "arm.lengths[0]"),
        ({"masses": [1e200, 1.0]}, "arm.masses[0]"),
        ({"masses": [1.0, 1e-200]}, "arm.masses[1]"),
    ],
)
def test_9_lengths_and_masses_outside_a_physical_range_are_refused(arm, key):
    with pytest.raises(ProblemError) as info:
        parse_problem({**BASE, "arm": {**BASE["arm"], **arm}}, source="p.yaml")
    assert f"p.yaml: {key}: must lie in [" in str(info.value) and "(a physical arm)" in str(info.value)


def test_9_the_edges_of_the_physical_range_still_solve_ik_exactly():
    for lengths in ((1e-3, 1e-3), (1e3, 5e2)):
        scale = lengths[0]
        problem = parse_problem({**BASE, "arm": {"lengths": list(lengths), "masses": [1.0, 1.0]},
                                 "start": {"xy": [1.2 * scale, -0.6 * scale]}, "goal": {"xy": [-0.4 * scale, 1.3 * scale]}})
        assert problem.arm.fk(problem.goal.q) == pytest.approx([-0.4 * scale, 1.3 * scale], rel=1e-12)


# ---------------------------------------------------------------------- low
def _start_long_batch(tmp_path, num=200):
    spec = {"sweep": {"base": BASE, "name": "long", "grid": {"goal.xy[0]": {"start": -0.6, "stop": 0.6, "num": num}}}}
    path = write_yaml(tmp_path / "long.yaml", spec)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "armopt", "batch", str(path), "--out", str(out), "-j", "2", "--no-progress", "--no-figures"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_cap_memory,
    )
    csv_path = out / "batch.csv"
    deadline = time.time() + 120
    while time.time() < deadline:  # until some rows are in
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > 3:
            break
        time.sleep(0.05)
    return process, out


def test_low_workers_die_with_a_killed_batch(tmp_path):
    process, out = _start_long_batch(tmp_path)
    workers = children(process.pid)
    alive = kill_and_find_orphans(process, workers)  # the main process only, not its group
    assert len(workers) >= 2
    assert not alive, f"orphaned workers: {[p.pid for p in alive]}"
    with (out / "batch.csv").open() as stream:  # what was recorded stays valid
        rows = list(csv.DictReader(stream))
    assert rows and all(r["status"] == "optimal" for r in rows)


def test_low_sigterm_stops_a_batch_as_ctrl_c_does(tmp_path):
    process, out = _start_long_batch(tmp_path)
    workers = children(process.pid)
    process.send_signal(signal.SIGTERM)  # the main process only, as a service manager sends it
    stdout, stderr = process.communicate(timeout=60)
    assert "Traceback" not in stderr, stderr
    assert process.returncode == 143
    assert "interrupted" in stdout
    summary = json.loads((out / "batch.json").read_text())
    assert summary["interrupted"] is True
    rows = list(csv.DictReader((out / "batch.csv").open()))
    assert 3 <= len(rows) < 200 and all(r["status"] == "optimal" for r in rows)
    assert not still_running(workers)


def test_low_repeated_ctrl_c_never_raises_from_a_lock(tmp_path):
    """Ctrl-C pressed three times, as an impatient user does: the batch stops once,
    cleanly (no 'release unlocked lock' or any other traceback)."""
    process, out = _start_long_batch(tmp_path)
    for _ in range(3):
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.05)
    stdout, stderr = process.communicate(timeout=60)
    assert "Traceback" not in stderr and "RuntimeError" not in stderr, stderr
    assert process.returncode == 130
    assert json.loads((out / "batch.json").read_text())["interrupted"] is True
    rows = list(csv.DictReader((out / "batch.csv").open()))
    assert rows and all(r["status"] == "optimal" for r in rows)


@pytest.mark.parametrize(
    "text, message",
    [
        (GOOD_TEXT + "duration: 2.0\n", "line 5, column 1: invalid YAML: duplicate key 'duration'"),
        (GOOD_TEXT.replace("masses: [1.0, 1.0]", "masses: [1.0, 1.0], masses: [2.0, 2.0]"), "duplicate key 'masses'"),
    ],
)
def test_low_duplicate_keys_are_an_error(tmp_path, text, message):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ProblemError) as info:
        armopt.load_problem(path)
    assert message in str(info.value) and str(info.value).startswith(f"{path}: ")


@pytest.mark.parametrize(
    "args, message",
    [
        (["solve", "FILE", "--starts", "0"], "argument --starts: must lie in [1,"),
        (["batch", "FILE", "--starts", "-2"], "argument --starts: must lie in [1,"),
        (["batch", "FILE", "-j", "0"], "argument -j/--jobs: must lie in [1,"),
        (["batch", "FILE", "-j", "two"], "argument -j/--jobs: expected a whole number"),
        (["track", "FILE", "--rate", "0"], "argument --rate: must lie in [1, 100000] Hz"),
        (["solve", "FILE", "--sample-rate", "-1"], "argument --sample-rate: must be > 0 and <= 100000 Hz"),
        (["track", "FILE", "--sample-rate", "nan"], "argument --sample-rate: must be > 0 and <= 100000 Hz"),
        (["batch", "FILE", "--max-problems", "0"], "argument --max-problems: must lie in [1,"),
        (["bench", "--global", "--seeds", "0,x"], "argument --seeds: expected seeds 0 to 4294967295 separated by commas"),
        (["bench", "--global", "--seeds", ",".join(map(str, range(17)))], "argument --seeds: at most 16 seeds, got 17"),
    ],
)
def test_low_bad_arguments_are_one_line_and_exit_code_2(tmp_path, args, message):
    args = [str(ROOT / "problems" / "reach.yaml") if a == "FILE" else a for a in args]
    result = run_capped(*args, "--out", tmp_path / "out", timeout=30)
    assert result.returncode == 2 and message in one_error_line(result)
    assert not (tmp_path / "out").exists()


def test_samples_past_the_bound_are_refused_before_anything_is_solved(tmp_path):
    """--sample-rate 1e5 Hz on a 10 s reach: a million rows, refused as an input
    error before the solve (it was checked only after the plan had been solved
    and written), and the other problem of the command still solved."""
    long = write_yaml(tmp_path / "long.yaml", {**BASE, "name": "long", "duration": 10.0})
    short = write_yaml(tmp_path / "short.yaml", {**BASE, "name": "short", "duration": 1.0})
    result = run_capped("solve", long, short, "--sample-rate", "100000", "--out", tmp_path / "out", "--no-figures", timeout=120)
    assert result.returncode == 2, result.stderr
    assert one_error_line(result) == (f"armopt: error: {long}: --sample-rate: duration 10 s x 100000 Hz = 1,000,002 samples "
                                      "is over the limit of 500,000")
    assert not (tmp_path / "out" / "long").exists()
    assert (tmp_path / "out" / "short" / "sampled.csv").exists()


def test_low_no_command_is_usage_and_exit_code_2():
    result = run_capped(timeout=30)
    assert result.returncode == 2 and result.stderr.startswith("usage: armopt") and "Traceback" not in result.stderr


def test_low_an_empty_range_or_an_empty_folder_is_an_input_error(tmp_path):
    spec = {"sweep": {"base": BASE, "grid": {"duration": {"start": 2.0, "stop": 1.0, "step": 0.1}}}}
    path = write_yaml(tmp_path / "empty.yaml", spec)
    (point,) = load_points(path)
    assert point.problem is None and "sweep.grid.duration: empty range: stop 1 is below start 2" in point.error
    result = run_capped("batch", path, "--out", tmp_path / "out", "--no-progress", timeout=60)
    assert result.returncode == 2
    (tmp_path / "nothing").mkdir()
    result = run_capped("batch", tmp_path / "nothing", "--out", tmp_path / "out2", timeout=60)
    assert result.returncode == 2 and "no problem files found in" in one_error_line(result)


@pytest.mark.parametrize("command", ["solve", "track", "batch"])
def test_low_an_empty_path_is_refused_not_read_as_the_current_folder(tmp_path, command):
    (tmp_path / "p.yaml").write_text(GOOD_TEXT)  # would be found if "" meant "."
    result = run_capped(command, "", "--out", tmp_path / "out", timeout=30, cwd=tmp_path)
    assert result.returncode == 2 and "an empty path" in one_error_line(result)
    result = run_capped(command, tmp_path / "p.yaml", "--out", "", timeout=30, cwd=tmp_path)
    assert result.returncode == 2 and "argument --out: expected a folder, got an empty path" in one_error_line(result)
    assert not (tmp_path / "out").exists() and not (tmp_path / "p").exists()


def test_low_an_empty_path_given_to_run_batch_is_a_row(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.yaml").write_text(GOOD_TEXT)
    inputs = gather([""])
    assert inputs.total == 1 and next(inputs.points()).error == "'': no such file (an empty path)"


def test_low_a_sweep_base_with_a_nul_byte_or_a_folder_is_a_row(tmp_path):
    (tmp_path / "nul.yaml").write_text('sweep: {base: "a\\0b", grid: {duration: [1.0]}}\n')
    (tmp_path / "dir.yaml").write_text('sweep: {base: "", grid: {duration: [1.0]}}\n')
    (nul,) = load_points(tmp_path / "nul.yaml")
    (folder,) = load_points(tmp_path / "dir.yaml")
    assert "sweep.base" in nul.error and "NUL byte" in nul.error
    assert "sweep.base" in folder.error and "it is a folder" in folder.error


def test_low_a_full_disk_names_the_file(tmp_path):
    """/dev/full fails every write with ENOSPC and no file name of its own."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    out = tmp_path / "out"
    out.mkdir()
    (out / "batch.csv").symlink_to("/dev/full")
    result = run_capped("batch", write_yaml(tmp_path / "p.yaml", BASE), "--out", out, "--no-progress", timeout=60)
    line = one_error_line(result)
    assert result.returncode == 2 and line == f"armopt: error: {out / 'batch.csv'}: No space left on device"


def test_low_a_full_disk_for_a_result_file_names_it(tmp_path, monkeypatch):
    from armopt import results

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")  # as a write reports it: no file name

    monkeypatch.setattr(results.os, "fdopen", full)
    with pytest.raises(OSError) as info:
        results.write_json(tmp_path / "summary.json", {"a": 1})
    assert info.value.filename == str(tmp_path / "summary.json")
    assert not list(tmp_path.iterdir())  # and no temporary left behind


def test_low_result_files_are_ordinary_files_and_an_npz_reads_back_whole(tmp_path, monkeypatch):
    """The atomic writers name their own temporaries: the files they leave are
    ordinary ones (the umask decides, as for any file the user makes), an npz
    made in memory reads back bit for bit, and a failed write leaves nothing."""
    from armopt import results

    old = os.umask(0o027)
    try:
        results.write_text_atomic(tmp_path / "a.csv", "t,q\n0,1\n")
        arrays = {"t": np.linspace(0.0, 1.0, 7), "coeffs": np.arange(24.0).reshape(2, 3, 4)}
        results.write_npz_atomic(tmp_path / "p.npz", **arrays)
    finally:
        os.umask(old)
    for name in ("a.csv", "p.npz"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o640
    with np.load(tmp_path / "p.npz") as data:
        assert sorted(data.files) == ["coeffs", "t"]
        assert all(np.array_equal(data[k], v) and data[k].dtype == v.dtype for k, v in arrays.items())
    assert (tmp_path / "a.csv").read_text() == "t,q\n0,1\n"

    real_fdopen, real_open = os.fdopen, os.open

    class Full:  # a stream whose write fails as on a full disk, closed as the real one is
        def __init__(self, handle, mode):
            self.stream = real_fdopen(handle, mode)

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.stream.close()

    monkeypatch.setattr(results.os, "fdopen", Full)
    with pytest.raises(OSError) as info:
        results.write_npz_atomic(tmp_path / "q.npz", t=np.zeros(3))
    assert info.value.filename == str(tmp_path / "q.npz") and info.value.errno == errno.ENOSPC
    monkeypatch.setattr(results.os, "fdopen", real_fdopen)

    def refused(name, *args, **kwargs):  # the temporary cannot be made: the error names the file asked for
        raise PermissionError(errno.EACCES, "Permission denied", str(name))

    monkeypatch.setattr(results.os, "open", refused)
    with pytest.raises(OSError) as info:
        results.write_text_atomic(tmp_path / "r.csv", "x\n")
    assert info.value.filename == str(tmp_path / "r.csv")
    monkeypatch.setattr(results.os, "open", real_open)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "p.npz"]  # no temporary left behind


def test_low_solve_accepts_a_mapping_or_says_what_it_wants():
    assert as_problem(dict(BASE)).transcription.intervals == 8
    with pytest.raises(ProblemError, match="expected a Problem, a mapping or a path"):
        as_problem(42)


def test_low_armopt_solve_of_a_dict_plans_it():
    plan = armopt.solve(dict(BASE))
    assert plan.success


def test_low_numpy_scalars_and_arrays_are_numbers_to_the_loader():
    data = {**BASE, "arm": {"lengths": np.array([1.0, 1.0]), "masses": [np.float64(1.0), np.int64(1)], "gravity": np.float32(9.81)},
            "duration": np.float64(1.0), "transcription": {"intervals": np.int64(8), "jit": np.bool_(False)}}
    problem = parse_problem(data)
    plain = parse_problem(BASE)
    assert problem.arm.lengths == plain.arm.lengths and problem.arm.masses == plain.arm.masses
    assert problem.arm.gravity == pytest.approx(9.81, rel=1e-7) and problem.transcription.intervals == 8
    with pytest.raises(ProblemError, match="arm.gravity: expected a number, got a string '9.81'"):
        parse_problem({**BASE, "arm": {**BASE["arm"], "gravity": "9.81"}}, source="p")


def test_low_arm_refuses_a_string_gravity():
    with pytest.raises((TypeError, ValueError)):
        armopt.Arm(gravity="9.81")


def test_low_a_300_character_name_is_refused_before_the_solve(tmp_path):
    path = write_yaml(tmp_path / "p.yaml", dict(BASE, name="n" * 300, transcription={"intervals": 400}))
    started = time.monotonic()
    result = run_capped("solve", path, "--out", tmp_path / "out", timeout=60)
    line = one_error_line(result)
    assert result.returncode == 2 and f"{path}: name: name is 300 bytes, over the limit of 200" in line
    assert time.monotonic() - started < 20
    assert not (tmp_path / "out").exists()


def test_low_a_run_batch_with_bad_jobs_says_so(tmp_path):
    with pytest.raises(BatchError, match="jobs: expected a whole number >= 1, got 0"):
        run_batch([tmp_path], tmp_path / "out", jobs=0, progress=False)


@pytest.mark.parametrize("duration, start, ok", [(1.0, 1.49, True), (1.0, 1.5, False), ({"free": True, "min": 0.5, "max": 2.0}, 2.4, True),
                                                 ({"free": True, "min": 0.5, "max": 2.0}, 2.5, False)])
def test_a_push_after_every_replay_has_ended_is_an_input_error(duration, start, ok):
    """A disturbance that starts at or after the replay's end (the longest
    duration + settle, 0.5 s) would never be applied: one line naming the key."""
    data = {**BASE, "duration": duration, "tracking": {"disturbance": {"force": [1.0, 0.0], "start": start, "duration": 0.1}}}
    if ok:
        assert parse_problem(data, source="p").tracking.disturbance.start == start
        return
    with pytest.raises(ProblemError, match=r"^p: tracking.disturbance.start: .* is at or after the replay's end .*never be applied$"):
        parse_problem(data, source="p")


@pytest.mark.parametrize("text, value", [("1e-06", 1e-06), ("1.0e9", 1.0e9), ("3e2", 300.0), ("-2", -2), ("0x1F", 31), (".5", 0.5),
                                         ("1_000", 1000), ("010", 10.0), ("1:30", "1:30"), ("12abc", "12abc")])
def test_numbers_are_read_as_yaml_1_2_reads_them(text, value):
    """PyYAML's YAML 1.1 read 1e-06 (docs/problem-format.md's own tolerance) as a
    string, 1:30 as 90 (base 60) and 010 as 8 (octal)."""
    from armopt.problem import parse_yaml

    got = parse_yaml(f"a: {text}", "p")["a"]
    assert got == value and type(got) is type(value)


def test_the_docs_tolerance_spelling_is_a_number_to_the_loader():
    from armopt.problem import parse_yaml

    data = parse_yaml("name: t\narm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}\nstart: {xy: [1.2, -0.6]}\ngoal: {xy: [-0.4, 1.3]}\n"
                      "duration: 1.0\ntranscription: {intervals: 8, tolerance: 1e-06}\n", "p")
    assert parse_problem(data, source="p").transcription.tolerance == 1e-06
    with pytest.raises(ProblemError, match=r"^p: duration: expected a number, got a string '1:30'$"):
        parse_problem(parse_yaml("name: t\narm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}\nstart: {xy: [1.2, -0.6]}\n"
                                 "goal: {xy: [-0.4, 1.3]}\nduration: 1:30\n", "p"), source="p")


def test_more_clearance_constraints_than_the_limit_are_refused_before_anything_is_built():
    """5000 intervals x 100 obstacles x 2 links ran out of memory in a traceback
    (std::bad_alloc in the NLP's assembly) after 74 s; refused at load, naming the
    key, and the finest mesh counts (the refinement's max_intervals)."""
    from armopt.problem import MAX_CLEARANCE_ROWS

    circles = [{"center": [1.5 * math.cos(a), 1.5 * math.sin(a)], "radius": 0.001} for a in np.linspace(0.3, 2.0, 30)]
    data = {**BASE, "obstacles": circles, "transcription": {"intervals": 5000}}
    with pytest.raises(ProblemError, match=r"^p: transcription.intervals: 5,000 intervals .* x 30 obstacles x 2 links = 300,000 clearance "
                                           r"constraints is over the limit of 100,000"):
        parse_problem(data, source="p")
    tip = parse_problem({**data, "collision": "end-effector", "transcription": {"intervals": 3000}}, source="p")  # 90,000 rows
    assert 3000 * 30 <= MAX_CLEARANCE_ROWS and tip.transcription.intervals == 3000
    with pytest.raises(ProblemError, match=r"^p: transcription.max_intervals: 4,000 intervals"):
        parse_problem({**data, "transcription": {"intervals": 100, "max_intervals": 4000}}, source="p")
    assert parse_problem({**data, "transcription": {"intervals": 100}}, source="p").transcription.interval_cap == 400  # 24,000 rows


def test_an_output_path_that_cannot_be_written_names_its_option_and_a_broken_summary_its_file(tmp_path):
    """--out onto a file, --mjcf onto a folder: the one line says which option; a
    report of a folder whose summary.json is cut short names that file."""
    problem = write_yaml(tmp_path / "p.yaml", BASE)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = run_capped("solve", problem, "--out", blocker, "--no-figures")
    assert result.returncode == 2 and one_error_line(result) == f"armopt: error: --out {blocker}/p: Not a directory"
    result = run_capped("export", problem, "--mjcf", tmp_path)
    assert result.returncode == 2 and one_error_line(result) == f"armopt: error: --mjcf {tmp_path}: Is a directory"
    broken = tmp_path / "plan"
    broken.mkdir()
    (broken / "summary.json").write_text('{"a":')
    result = run_capped("report", broken)
    line = one_error_line(result)
    assert result.returncode == 2 and line.startswith(f"armopt: error: {broken}/summary.json: not a file armopt wrote (invalid JSON")


def test_an_empty_name_for_init_a_control_character_and_both_figure_flags_are_one_line(tmp_path):
    result = run_capped("init", "", cwd=tmp_path)
    assert result.returncode == 2 and "init: '' is not a name" in one_error_line(result) and not list(tmp_path.iterdir())
    from armopt.problem import parse_yaml

    with pytest.raises(ProblemError, match=r"^p: line 2: invalid YAML: character #x0000: control characters are not allowed$"):
        parse_yaml('name: t\nx: "a\x00b"\n', "p")
    result = run_capped("batch", "--figures", "--no-figures", tmp_path)
    assert result.returncode == 2 and "--no-figures: not allowed with argument --figures" in result.stderr
