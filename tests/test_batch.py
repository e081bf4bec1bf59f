"""Batches: sweep expansion, bad inputs among good ones, resume, executors, interruption."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from armopt.batch import collect, run_batch
from armopt.sweep import expand, load_points, set_dotted


BASE = {
    "arm": {"lengths": [1.0, 1.0], "masses": [1.0, 1.0]},
    "start": {"xy": [1.2, -0.6]},
    "goal": {"xy": [-0.4, 1.3]},
    "duration": 1.0,
    "transcription": {"intervals": 20},
    "search": {"mode": "local"},  # batch plumbing, not the search: the infeasible one fails in 1 s, not the search's 30 s budget
}


def write_yaml(path, data):
    import yaml

    path.write_text(yaml.safe_dump(data))
    return path


def test_grid_is_a_cartesian_product_with_stable_readable_names(tmp_path):
    spec = {"sweep": {"base": BASE, "name": "s", "grid": {"goal.xy[0]": {"start": -0.5, "stop": 0.5, "num": 3}, "duration": [1.0, 2.0]}}}
    points = expand(tmp_path / "s.yaml", spec)
    assert len(points) == 6
    assert points[0].name == "s__goal.xy.0=-0.5__duration=1"
    assert [p.problem.duration.value for p in points[:2]] == [1.0, 2.0]
    assert points[-1].problem.goal.xy == (0.5, 1.3)
    again = expand(tmp_path / "s.yaml", spec)
    assert [p.name for p in again] == [p.name for p in points]


def test_zip_and_ranges_and_nested_keys(tmp_path):
    spec = {
        "sweep": {
            "base": BASE,
            "grid": {"arm.masses": [[1.0, 1.0], [2.0, 0.5]]},
            "zip": {"duration": {"start": 0.5, "stop": 1.5, "step": 0.5}, "transcription.intervals": [10, 20, 30]},
        }
    }
    points = expand(tmp_path / "z.yaml", spec)
    assert len(points) == 6
    assert [(p.problem.duration.value, p.problem.transcription.intervals) for p in points[:3]] == [(0.5, 10), (1.0, 20), (1.5, 30)]
    assert points[3].problem.arm.masses == (2.0, 0.5)


def test_bad_grid_points_are_input_errors_and_the_rest_stays(tmp_path):
    spec = {"sweep": {"base": BASE, "grid": {"goal.xy[0]": [0.0, 3.0]}}}
    points = expand(tmp_path / "g.yaml", spec)
    assert points[0].problem is not None and points[1].problem is None
    assert "goal.xy: point (3, 1.3) is outside the reachable annulus" in points[1].error


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"sweep": {"grid": {"duration": [1]}}}, "sweep.base: missing required key"),
        ({"sweep": {"base": BASE, "grid": {"duration": {"start": 1, "stop": 2}}}}, "give exactly one of num or step"),
        ({"sweep": {"base": BASE, "zip": {"duration": [1, 2], "transcription.intervals": [10]}}}, "same length"),
        ({"sweep": {"base": BASE, "grid": {"goal.xy[5]": [1]}}}, "sweep.grid.goal.xy[5]: the base problem has no goal.xy[5]"),
    ],
)
def test_bad_sweep_files_are_one_input_error(tmp_path, spec, message):
    path = write_yaml(tmp_path / "bad_sweep.yaml", spec)
    (point,) = load_points(path)
    assert point.problem is None and message in point.error and str(path) in point.error


def test_set_dotted():
    data = {"a": {"b": [1, 2]}}
    set_dotted(data, "a.b[1]", 5)
    set_dotted(data, "a.c.d", 7)
    assert data == {"a": {"b": [1, 5], "c": {"d": 7}}}


def _rows(folder):
    with (folder / "batch.csv").open() as stream:
        return {r["name"]: r for r in csv.DictReader(stream)}


@pytest.fixture
def mixed(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    write_yaml(inputs / "good.yaml", BASE)
    write_yaml(inputs / "weak.yaml", dict(BASE, limits={"torque": [1.0, 1.0]}))
    (inputs / "broken.yaml").write_text("arm: {lengths: [1, 1]\n")
    write_yaml(inputs / "grid.yaml", {"sweep": {"base": BASE, "name": "grid", "grid": {"goal.xy[0]": [-0.4, 5.0]}}})
    return inputs


def test_a_batch_with_bad_and_infeasible_problems_completes_and_records_each(mixed, tmp_path):
    out = tmp_path / "out"
    result = run_batch([mixed], out, jobs=2, progress=False)
    rows = _rows(out)
    assert set(rows) == {"good", "weak", "broken", "grid__goal.xy.0=-0.4", "grid__goal.xy.0=5"}
    assert rows["good"]["status"] == "optimal"
    assert rows["weak"]["success"] == "False" and rows["weak"]["status"] not in ("optimal", "input-error")
    assert rows["broken"]["status"] == "input-error" and "invalid YAML" in rows["broken"]["error"]
    # an unreachable grid point is expected, not an input error: counted apart and skipped
    assert rows["grid__goal.xy.0=5"]["status"] == "unreachable" and "annulus" in rows["grid__goal.xy.0=5"]["error"]
    assert rows["grid__goal.xy.0=-0.4"]["goal.xy[0]"] == "-0.4"
    assert result.exit_code == 2
    summary = json.loads((out / "batch.json").read_text())
    assert summary["counts"] == {"total": 5, "solved": 2, "failed": 1, "input_error": 1, "unreachable": 1, "reused": 0}
    assert (out / "good" / "summary.json").exists() and (out / "weak" / "summary.json").exists()


def test_resume_skips_what_is_done_and_redoes_what_changed(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    write_yaml(inputs / "a.yaml", BASE)
    write_yaml(inputs / "b.yaml", dict(BASE, duration=1.2))
    out = tmp_path / "out"
    run_batch([inputs], out, jobs=1, progress=False)
    first = _rows(out)
    result = run_batch([inputs], out, jobs=1, progress=False)
    assert result.counts["reused"] == 2
    assert _rows(out)["a"]["cost"] == first["a"]["cost"]
    write_yaml(inputs / "b.yaml", dict(BASE, duration=1.5))
    result = run_batch([inputs], out, jobs=1, progress=False)
    rows = _rows(out)
    assert rows["a"]["reused"] == "True" and rows["b"]["reused"] == "False"
    assert float(rows["b"]["duration"]) == 1.5


def test_results_agree_across_executors(tmp_path):
    spec = {"sweep": {"base": BASE, "name": "e", "grid": {"goal.xy[0]": [-0.6, -0.2, 0.2]}}}
    path = write_yaml(tmp_path / "e.yaml", spec)
    costs = {}
    for label, kwargs in (("serial", {"jobs": 1}), ("processes", {"jobs": 2}), ("dask", {"jobs": 2, "dask": True})):
        out = tmp_path / label
        result = run_batch([path], out, progress=False, **kwargs)
        assert result.exit_code == 0
        costs[label] = {name: float(r["cost"]) for name, r in _rows(out).items()}
        assert json.loads((out / "batch.json").read_text())["executor"] == label
    assert costs["serial"].keys() == costs["processes"].keys() == costs["dask"].keys()
    for name, cost in costs["serial"].items():
        assert costs["processes"][name] == pytest.approx(cost, rel=1e-12)
        assert costs["dask"][name] == pytest.approx(cost, rel=1e-12)


def test_an_interrupted_batch_leaves_a_valid_csv(tmp_path):
    spec = {"sweep": {"base": BASE, "name": "long", "grid": {"goal.xy[0]": {"start": -0.6, "stop": 0.6, "num": 40}}}}
    path = write_yaml(tmp_path / "long.yaml", spec)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "armopt", "batch", str(path), "--out", str(out), "-j", "2", "--no-progress", "--no-figures"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    csv_path = out / "batch.csv"
    deadline = time.time() + 120
    while time.time() < deadline:  # wait until some rows are in
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > 3:
            break
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    stdout, stderr = process.communicate(timeout=120)
    assert "Traceback" not in stderr, stderr
    assert process.returncode == 130
    with csv_path.open() as stream:
        rows = list(csv.DictReader(stream))
    assert 3 <= len(rows) < 40
    assert all(r["status"] == "optimal" and float(r["cost"]) > 0 for r in rows)
    assert json.loads((out / "batch.json").read_text())["interrupted"] is True
    assert "interrupted" in stdout


def test_collect_finds_files_in_folders_and_keeps_names_unique(tmp_path):
    (tmp_path / "x").mkdir()
    write_yaml(tmp_path / "x" / "p.yaml", dict(BASE, name="same"))
    write_yaml(tmp_path / "q.yaml", dict(BASE, name="same"))
    names = [p.name for p in collect([tmp_path])]
    assert sorted(names) == ["same", "same__2"]


def test_the_cli_batch_draws_the_views(tmp_path):
    spec = {"sweep": {"base": BASE, "name": "m", "grid": {"goal.xy[0]": [-0.5, 0.0, 0.5], "goal.xy[1]": [0.8, 1.2], "goal.elbow": ["positive", "negative"]}}}
    path = write_yaml(tmp_path / "m.yaml", spec)
    result = subprocess.run(
        [sys.executable, "-m", "armopt", "batch", str(path), "--out", str(tmp_path / "out"), "--no-progress"],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "effort_map.png").stat().st_size > 10000
    assert "12 solved" in result.stdout


def test_a_batch_into_a_pipe_draws_no_progress_bar(tmp_path):
    import subprocess
    import sys

    import yaml

    (tmp_path / "p.yaml").write_text(yaml.safe_dump(BASE))
    done = subprocess.run([sys.executable, "-m", "armopt", "batch", str(tmp_path / "p.yaml"), "--out", str(tmp_path / "out"), "--local"],
                          capture_output=True, timeout=600)  # bytes: text mode would turn the bar's \r into newlines
    assert done.returncode == 0, done.stderr
    assert b"\r" not in done.stderr and b"problem/s" not in done.stderr


def test_a_result_is_reused_only_where_the_machine_gives_the_same_form(monkeypatch):
    """``transcription.form: auto`` solves Hermite-Simpson compressed where the
    functions compile and separated where they do not, and the forms can end in
    different optima: the batch's key of a result tells the two apart, and a form
    asked for (or another scheme) does not depend on the machine."""
    from armopt import localsolve
    from armopt.batch import Options, content_hash
    from armopt.problem import parse_problem
    from armopt.sweep import Point

    def key(data, compiles):
        monkeypatch.setattr(localsolve, "compiles", lambda problem, *a: compiles)
        return content_hash(Point("p", "<test>", (), parse_problem(data, source="<test>")), Options())

    auto = dict(BASE)
    assert key(auto, True) != key(auto, False)
    for pinned in ({"form": "compressed"}, {"method": "radau"}):
        data = dict(BASE, transcription=dict(BASE["transcription"], **pinned))
        assert key(data, True) == key(data, False)
