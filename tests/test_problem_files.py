"""The problem file format: strict loading, one-line errors that name file and key."""

import csv
import json
import os
import subprocess
import sys
import textwrap

import pytest

import armopt
from armopt import ProblemError, nlp

from conftest import ROOT

GOOD = """
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
"""


def write(tmp_path, text, name="p.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_good_file_loads_with_documented_defaults(tmp_path):
    problem = armopt.load_problem(write(tmp_path, GOOD, "my_reach.yaml"))
    assert problem.name == "my_reach"
    assert problem.arm.gravity == 9.81 and problem.arm.actuation == "absolute"
    assert problem.transcription.method == "hermite-simpson" and problem.transcription.intervals == 50
    assert problem.transcription.jit == "auto"
    assert problem.cost.effort == 1.0 and problem.cost.time == 0.0
    assert problem.start.velocity == (0.0, 0.0) and problem.start.elbow == "positive"
    assert problem.arm.fk(problem.goal.q) == pytest.approx([-0.4, 1.3])


def test_joint_angle_endpoints_and_free_duration(tmp_path):
    text = GOOD.replace("start: {xy: [1.2, -0.6]}", "start: {q: [-1.3, 0.37], velocity: [0.1, 0.0]}").replace(
        "duration: 1.0", "duration: {free: true, min: 0.3, max: 4.0}"
    )
    problem = armopt.load_problem(write(tmp_path, text))
    assert problem.start.q == (-1.3, 0.37) and problem.start.xy is None
    assert problem.duration.free and problem.duration.guess == pytest.approx((0.3 * 4.0) ** 0.5)


BAD = [
    ("arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}\nstart: {xy: [1.2, -0.6]}\ngoal: {xy: [3.0, 0.0]}\nduration: 1.0",
     "goal.xy: point (3, 0) is outside the reachable annulus 0 <= r <= 2"),
    (GOOD + "colour: red\n", "colour: unknown key"),
    (GOOD.replace("start: {xy: [1.2, -0.6]}", "start: {xy: [1.2, -0.6], elbow: up}"), "start.elbow: expected one of positive, negative, got 'up'"),
    (GOOD.replace("lengths: [1.0, 1.0]", "lengths: [1.0]"), "arm.lengths: expected a list of 2 numbers, got 1"),
    (GOOD.replace("lengths: [1.0, 1.0]", "lengths: [1.0, -1.0]"), "arm.lengths[1]: must be > 0"),
    (GOOD.replace("masses: [1.0, 1.0]", "masses: [1.0, .nan]"), "arm.masses[1]: expected a finite number"),
    (GOOD.replace("masses: [1.0, 1.0]", "masses: [1.0, one]"), "arm.masses[1]: expected a number, got a string 'one'"),
    (GOOD.replace("duration: 1.0", "duration: -1"), "duration: must be >= 0.01"),
    (GOOD.replace("duration: 1.0", ""), "duration: missing required key"),
    # A misspelt required key is named as the file spells it, with the key it lacks.
    (GOOD.replace("duration: 1.0", "duraton: 1.0"), "duraton: unknown key (did you mean duration, which is required?)"),
    (GOOD.replace("lengths: [1.0, 1.0]", "lenghts: [1.0, 1.0]"), "arm.lenghts: unknown key (did you mean lengths, which is required?)"),
    (GOOD + "obstacles: [{centre: [0, 1], radius: 0.1}]\n", "obstacles[0].centre: unknown key (did you mean center, which is required?)"),
    (GOOD.replace("masses: [1.0, 1.0]", "masses: [1.0, 1.0], gravty: 3"), "arm.gravty: unknown key (did you mean gravity? expected one of"),
    (GOOD + "transcription: {method: euler}\n", "transcription.method: expected one of trapezoidal, hermite-simpson, radau"),
    (GOOD + "transcription: {intervals: 2.5}\n", "transcription.intervals: expected a whole number"),
    (GOOD + "transcription: {method: trapezoidal, degree: 3}\n", "transcription.degree: degree goes with method: radau only"),
    (GOOD + "transcription: {method: radau, form: compressed}\n", "transcription.form: form goes with method: hermite-simpson only"),
    (GOOD + "transcription: {form: squeezed}\n", "transcription.form: expected one of auto, compressed, separated"),
    (GOOD + "transcription: {jit: yes please}\n", "transcription.jit: expected true, false or auto, got 'yes please'"),
    (GOOD + "limits: {torque: [10, 0]}\n", "limits.torque[1]: must be > 0"),
    (GOOD + "limits: {elbow: [2.0, 1.0]}\n", "limits.elbow: lower bound 2 is above upper bound 1"),
    (GOOD + "limits: {elbow: [2.0, 3.0]}\n", "start.xy: elbow angle q2 - q1"),
    (GOOD + "obstacles: [{center: [1.2, -0.6], radius: 0.1}]\n", "start.xy: the end effector at (1.2, -0.6) lies inside obstacles[0]"),
    (GOOD + "obstacles: [{center: [0, 1]}]\n", "obstacles[0].radius: missing required key"),
    (GOOD + "cost: {time: 1.0}\n", "cost.time: a time weight needs a free duration"),
    (GOOD.replace("duration: 1.0", "duration: {free: true, min: 2, max: 1}"), "duration.max: must be > duration.min"),
    # a key YAML reads as null is named as the file spells it, not as Python's None
    (GOOD + "null: 3\n", "null: unknown key (expected one of: "),
    # a required key misspelt too far for difflib (arn: 0.67) is named, not only the one missing
    (GOOD.replace("arm:", "arn:"), "arn: unknown key (arm, which is required, is missing; expected one of: arm, "),
    # an empty window (the search drew from it and failed with numpy's "high - low < 0")
    (GOOD.replace("duration: 1.0", "duration: {free: true, min: 1, max: 1}"), "duration.max: must be > duration.min (1), got 1"),
    # a motion of 1e-308 s solved to velocities of 1e306 rad/s and NaN torques
    (GOOD.replace("duration: 1.0", "duration: 1.0e-308"), "duration: must be >= 0.01, got 1e-308"),
    (GOOD.replace("duration: 1.0", "duration: {free: true, min: 1.0e-300, max: 1.0e-299}"), "duration.min: must be >= 0.01, got 1e-300"),
    (GOOD + "tracking: {controllers: [{kind: pid}]}\n", "tracking.controllers[0].kind: expected one of virtual-spring"),
    (GOOD + "tracking: {controllers: [{kind: joint-pd, stiffness: 3}]}\n", "tracking.controllers[0].stiffness: unknown key"),
    ("arm: [1, 2]\n", "arm: expected a mapping, got a list"),
    ("- 1\n- 2\n", "(top level): expected a mapping, got a list"),
    ("arm: {lengths: [1, 1]\n", "invalid YAML"),
    (GOOD.replace("start: {xy: [1.2, -0.6]}", "start: {xy: [1.2, -0.6], q: [0, 0]}"), "start: give exactly one of xy"),
]


@pytest.mark.parametrize("text, expected", BAD, ids=[e.split(":")[0] for _, e in BAD])
def test_bad_input_is_one_line_naming_file_and_key(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(ProblemError) as info:
        armopt.load_problem(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert expected in message
    assert "\n" not in message


def test_missing_file():
    with pytest.raises(ProblemError, match="no such file"):
        armopt.load_problem("does/not/exist.yaml")


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "armopt", *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600
    )


@pytest.mark.parametrize("text, expected", BAD[:6], ids=[e.split(":")[0] for _, e in BAD[:6]])
def test_cli_reports_input_errors_in_one_line_with_exit_code_2(tmp_path, text, expected):
    path = write(tmp_path, text)
    result = run_cli("solve", path, "--out", tmp_path / "out")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_cli_solves_writes_files_and_goes_on_past_a_bad_file(tmp_path):
    good = write(tmp_path, GOOD, "good.yaml")
    bad = write(tmp_path, GOOD + "colour: red\n", "bad.yaml")
    result = run_cli("solve", bad, good, "--out", tmp_path / "out")
    assert result.returncode == 2  # an input error wins over success
    folder = tmp_path / "out" / "good"
    import csv
    import json

    summary = json.loads((folder / "summary.json").read_text())
    for key in ("name", "status", "success", "cost", "effort", "duration", "solve_time_s", "iterations", "method", "intervals", "max_defect", "replay_error"):
        assert key in summary
    assert summary["status"] == "optimal" and summary["success"] is True
    rows = list(csv.DictReader((folder / "trajectory.csv").open()))
    assert len(rows) == summary["intervals"] + 1 and {"t", "q1", "q2", "qd1", "qd2", "tau1", "tau2"} <= set(rows[0])
    assert [float(rows[0]["q1"]), float(rows[0]["q2"])] == pytest.approx(summary["start_q"], abs=1e-11)
    assert [float(rows[-1]["x"]), float(rows[-1]["y"])] == pytest.approx([-0.4, 1.3], abs=1e-9)
    assert float(rows[-1]["t"]) == pytest.approx(summary["duration"])
    assert (folder / "joints.png").stat().st_size > 10000 and (folder / "workspace.png").exists()


def test_a_new_plan_leaves_no_file_of_the_folders_earlier_plan(tmp_path):
    """solve into a folder where track and --animate had written: the tracking
    files, the animation, the alternatives and the report were the earlier
    plan's, and a report drawn now would show them beside the new plan. They go;
    files that are not armopt's stay."""
    from armopt.results import PLAN_OUTPUTS

    good = write(tmp_path, GOOD, "good.yaml")
    folder = tmp_path / "out" / "good"
    folder.mkdir(parents=True)
    stale = ["tracking.json", "tracking.npz", "tracking_paths.png", "tracking_error.png", "animation.gif", "alternatives.png",
             "report.html", "sampled.csv", "sampled.npz", "joints.png", "summary.json"]
    assert set(stale) <= set(PLAN_OUTPUTS)
    for name in stale:
        (folder / name).write_text("an earlier plan's\n")
    (folder / "notes.txt").write_text("mine\n")
    result = run_cli("solve", good, "--out", tmp_path / "out", "--no-figures")
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt", "plan.npz", "summary.json", "trajectory.csv"]
    assert (folder / "notes.txt").read_text() == "mine\n" and '"status": "optimal"' in (folder / "summary.json").read_text()


def test_cli_exit_code_1_for_an_infeasible_problem_with_files_written(tmp_path):
    path = write(tmp_path, GOOD + "limits: {torque: [1.0, 1.0]}\n", "weak.yaml")
    result = run_cli("solve", path, "--out", tmp_path / "out", "--no-figures")
    assert result.returncode == 1
    import json

    summary = json.loads((tmp_path / "out" / "weak" / "summary.json").read_text())
    assert summary["success"] is False and summary["status"] != "optimal"
    assert "NaN" not in (tmp_path / "out" / "weak" / "summary.json").read_text()


def test_help_and_version():
    assert run_cli("--version").stdout.startswith("armopt ")
    help_text = run_cli("--help").stdout
    assert "solve" in help_text


def test_an_unwritable_output_folder_is_one_line_and_exit_code_2(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = run_cli("solve", ROOT / "problems" / "reach.yaml", "--out", blocker / "out", "--no-figures")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_a_sweep_file_given_to_solve_points_to_batch(tmp_path):
    path = write(tmp_path, "sweep: {base: x.yaml, grid: {duration: [1]}}\n")
    with pytest.raises(ProblemError, match="this is a sweep file; run it with armopt batch"):
        armopt.load_problem(path)


def test_two_files_of_one_name_get_two_folders(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, second = write(tmp_path / "a", GOOD, "reach.yaml"), write(tmp_path / "b", GOOD, "reach.yaml")
    result = run_cli("solve", first, second, "--out", tmp_path / "out", "--no-figures")
    assert result.returncode == 0
    assert (tmp_path / "out" / "reach" / "summary.json").exists()
    assert (tmp_path / "out" / "reach__2" / "summary.json").exists()


def test_jit_without_a_compiler_is_one_line_naming_file_and_key(tmp_path):
    """The compiler is looked for when the NLP is built; its absence is an input
    error like any other: one line, exit code 2, no files; a batch records it
    for each problem and goes on."""
    path = write(tmp_path, GOOD + "transcription: {intervals: 6, jit: true}\n")
    env = {**os.environ, "CC": "no-such-cc"}
    result = subprocess.run([sys.executable, "-m", "armopt", "solve", path, "--out", tmp_path / "out"],
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [f"armopt: error: {path}: transcription.jit: true (or --jit) needs a C compiler: no 'no-such-cc' on this machine (set CC, or turn jit off)"]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    other = write(tmp_path, GOOD.replace("duration: 1.0", "duration: 1.1") + "transcription: {intervals: 6}\n", "other.yaml")
    result = subprocess.run([sys.executable, "-m", "armopt", "batch", path, other, "--out", tmp_path / "b", "--no-progress", "-j", "1"],
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    rows = {r["name"]: r for r in csv.DictReader((tmp_path / "b" / "batch.csv").open())}
    assert rows["p"]["status"] == "input-error" and "transcription.jit" in rows["p"]["error"]
    assert rows["other"]["status"] == "optimal"


@pytest.mark.skipif(not nlp.has_compiler(), reason="no C compiler for jit")
def test_cli_jit_flag_compiles_and_says_so(tmp_path):
    path = write(tmp_path, GOOD + "transcription: {intervals: 6}\n")
    result = run_cli("solve", path, "--jit", "--no-figures", "--out", tmp_path / "out")
    assert result.returncode == 0, result.stderr
    assert "(compiled functions)" in result.stdout
    summary = json.loads((tmp_path / "out" / "p" / "summary.json").read_text())
    assert summary["jit"] is True and summary["success"]


@pytest.mark.parametrize("grid, said", [
    # a key the base does not have where it points
    ("    goal.xyz[0]: [0.1, 0.2, 0.3]\n", "sweep.grid.goal.xyz[0]: the base problem has no goal.xyz[0] (did you mean goal.xy?)"),
    ("    goal.xy[2]: [0.1, 0.2, 0.3]\n", "sweep.grid.goal.xy[2]: the base problem has no goal.xy[2]"),
    # a key that sets fine into the base (goal is a mapping) and that every point would fail on alike
    ("    goal.elbw: [positive, negative]\n    duration: [1.0, 1.5]\n", "sweep.grid.goal.elbw: unknown key (did you mean elbow?"),
])
def test_a_bad_grid_key_is_said_once_for_the_whole_sweep(tmp_path, grid, said):
    (tmp_path / "base.yaml").write_text(GOOD)
    sweep = tmp_path / "s.yaml"
    sweep.write_text("sweep:\n  base: base.yaml\n  name: s\n  grid:\n" + grid)
    for command in (("check", sweep), ("batch", sweep, "--out", tmp_path / "out", "--no-progress")):
        done = run_cli(*command)
        assert done.returncode == 2
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"armopt: error: {sweep}: {said}"), done.stderr


def test_a_misspelt_sweep_key_gets_a_suggestion(tmp_path):
    (tmp_path / "base.yaml").write_text(GOOD)
    sweep = tmp_path / "s.yaml"
    sweep.write_text("sweep:\n  base: base.yaml\n  gird:\n    duration: [1.0, 1.5]\n")
    done = run_cli("check", sweep)
    assert done.returncode == 2
    assert done.stderr.strip() == f"armopt: error: {sweep}: sweep.gird: unknown key (did you mean grid? expected base, grid, zip, name)"


def test_check_reads_a_folder_as_batch_does(tmp_path):
    folder = tmp_path / "problems"
    (folder / "deeper").mkdir(parents=True)
    (folder / "a.yaml").write_text(GOOD)
    (folder / "deeper" / "b.yml").write_text(GOOD.replace("duration: 1.0", "duraton: 1.0") if "duration: 1.0" in GOOD else GOOD + "bogus: 1\n")
    done = run_cli("check", folder)
    assert done.returncode == 2
    assert f"{folder / 'a.yaml'}: ok" in done.stdout
    errors = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(errors) == 1 and str(folder / "deeper" / "b.yml") in errors[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    done = run_cli("check", empty)
    assert done.returncode == 2 and "no .yaml or .yml files" in done.stderr


def test_a_sweep_of_many_keys_checks_a_bounded_number_of_their_names(monkeypatch):
    # Each name check copies the base and parses it: a sweep of thousands of keys must not pay that for each.
    from armopt import sweep

    calls = []
    real = sweep.parse_problem
    monkeypatch.setattr(sweep, "parse_problem", lambda *a, **k: calls.append(1) or real(*a, **k))
    import yaml

    base = yaml.safe_load(GOOD)
    spec = {"sweep": {"base": base, "grid": {f"cost.k{i}": [1.0] for i in range(sweep.MAX_NAME_CHECKS + 50)}}}
    with pytest.raises(ProblemError, match=r"sweep\.grid\.cost\.k0: unknown key"):  # the first is checked, and said
        sweep.parse_sweep("s.yaml", spec)
    spec = {"sweep": {"base": base, "grid": {f"goal.xy[{i % 2}]": [0.5] for i in range(2)} | {f"x{i}.y": [1.0] for i in range(200)}}}
    calls.clear()
    sweep.parse_sweep("s.yaml", spec)  # x0.y ...: not keys the probe can name (x0 is unknown): no sweep error
    assert len(calls) == sweep.MAX_NAME_CHECKS


def test_an_empty_list_key_is_no_items_for_via_points_as_for_obstacles():
    """A template's list with its items commented out leaves `via:` or `obstacles:`
    empty (YAML's null): none, for both (via: was refused, obstacles: accepted)."""
    from armopt.problem import parse_problem, parse_yaml

    plain = parse_problem(parse_yaml(GOOD, "p"), source="p")
    empty = parse_problem(parse_yaml(GOOD + "via:\nobstacles:\n", "p"), source="p")
    assert empty.via == plain.via == () and empty.obstacles == plain.obstacles == ()
