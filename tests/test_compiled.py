"""The compiled stage functions and their cache (armopt.compiled): the same
numbers as CasADi's own evaluation, compiled once and loaded after, the
policy of ``transcription.jit: auto``, and a cache that stays bounded."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from armopt import compiled, nlp
from armopt.localsolve import compiles, structure_of
from armopt.searchspace import candidate_guesses
from conftest import make_problem

needs_cc = pytest.mark.skipif(not compiled.has_compiler(), reason="no C compiler")


def _stage_functions(problem):
    from armopt import assembly, layout, stages, transcription

    structure = structure_of(problem, "ipopt")
    scheme = transcription.get(structure.method, structure.degree)
    parameters = layout.Parameters(structure.obstacles, structure.intervals, nlp.bodies(structure), None)
    blocks = layout.stage_layout(structure, scheme)
    one = stages.stage(structure, scheme, parameters, blocks, {"cse": True})
    rows = one.gap.numel() + one.collocation.numel() + one.inequalities.numel()
    stage = (one.s, one.w, one.s_next, one.p, __import__("casadi").vertcat(one.gap, one.collocation, one.inequalities), one.effort, rows)
    return assembly.stage_derivatives(stage, "ipopt", {"cse": True})


@needs_cc
def test_a_compiled_library_gives_casadis_numbers_bit_for_bit_and_is_compiled_once(tmp_path, monkeypatch):
    functions = _stage_functions(make_problem(limits={"torque": [40, 40]}))
    loaded = compiled.compiled(functions, tmp_path)
    assert loaded is not None and [f.name() for f in loaded] == [f.name() for f in functions]
    assert len(list(tmp_path.glob("armopt-stage-*.so"))) == 1
    rng = np.random.default_rng(3)
    for mine, theirs in zip(loaded, functions):
        for _ in range(3):
            args = [rng.normal(size=theirs.size_in(i)) for i in range(theirs.n_in())]
            for a, b in zip(mine.call(args), theirs.call(args)):
                assert np.array_equal(np.asarray(a), np.asarray(b)), theirs.name()  # no -ffast-math: the same operations
    # The second time, the library is loaded: the compiler is not called.
    monkeypatch.setattr(compiled, "_compile", lambda code, target: pytest.fail("compiled again"))
    assert compiled.compiled(functions, tmp_path) is not None


@needs_cc
def test_a_changed_function_gets_a_library_of_its_own(tmp_path):
    one = _stage_functions(make_problem())
    other = _stage_functions(make_problem(limits={"velocity": [5, 5]}))
    assert compiled.library_path(one, tmp_path) != compiled.library_path(other, tmp_path)
    assert compiled.library_path(one, tmp_path) == compiled.library_path(_stage_functions(make_problem()), tmp_path)


def test_a_failing_compiler_leaves_the_functions_as_they_are_and_is_not_asked_again(tmp_path, monkeypatch):
    monkeypatch.setattr(compiled, "_FAILED", {})
    monkeypatch.setenv("CC", "false")  # exists, and fails
    functions = _stage_functions(make_problem())
    with pytest.warns(UserWarning, match="false failed"):
        assert compiled.compiled(functions, tmp_path) is None
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    assert compiled.failed() and not compiled.available()
    monkeypatch.setattr(compiled, "_compile", lambda code, target: pytest.fail("asked again"))
    assert compiled.compiled(functions, tmp_path) is None


def test_the_command_line_says_a_failing_compiler_in_one_line_and_solves_all_the_same(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    reach = Path(__file__).resolve().parents[1] / "problems" / "reach.yaml"
    env = dict(os.environ, CC="false", ARMOPT_CACHE_DIR=str(tmp_path / "cache"))
    done = subprocess.run([sys.executable, "-m", "armopt", "solve", str(reach), "--local", "--no-figures", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    said = [line for line in done.stderr.splitlines() if line.strip()]
    assert said == [said[0]] and said[0].startswith("armopt: warning: false failed"), done.stderr  # one line, no source quoted
    assert "optimal" in done.stdout


@needs_cc
def test_a_compiled_solve_is_the_interpreted_solve(tmp_path, monkeypatch):
    """The same iterations and the same cost on the basic reach, by either solver."""
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path))
    from armopt.run import run

    problem = make_problem()
    for solver in ("ipopt", "fatrop"):
        structure = structure_of(problem, solver)
        assert structure.jit  # auto: a compiler and a cache folder
        outcomes = []
        for jit in (False, True):
            built = nlp.build(dataclasses.replace(structure, jit=jit))
            assert built.compiled == jit  # the derivatives really are the compiled ones
            guess = candidate_guesses(problem, 1)[0]
            lbx, ubx = built.bounds(problem)
            outcomes.append(run(built, built.pack(problem, guess.winding, guess.duration), lbx, ubx, built.guess_vector(problem, guess)))
        plain, fast = outcomes
        assert plain.status == fast.status == "optimal" and plain.iterations == fast.iterations
        assert fast.f == pytest.approx(plain.f, rel=1e-12)


def test_auto_compiles_only_where_the_cache_serves(tmp_path, monkeypatch):
    problem = make_problem()
    monkeypatch.setenv("ARMOPT_CACHE_DIR", "off")
    assert not compiled.available() and not compiles(problem)
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-cc")
    assert not compiles(problem)  # no compiler: not compiled, and no error
    monkeypatch.delenv("CC")
    if compiled.has_compiler():
        assert compiles(problem) and not compiles(problem, casadi_differentiates=True)
    never, always = make_problem(transcription={"jit": False}), make_problem(transcription={"jit": True})
    assert not compiles(never) and compiles(always) and compiles(always, casadi_differentiates=True)


def test_the_cache_keeps_the_most_recently_used_libraries(tmp_path):
    for i in range(6):
        path = tmp_path / f"armopt-stage-{i}.so"
        path.write_bytes(b"")
        os.utime(path, (1000 + i, 1000 + i))
    (tmp_path / "unrelated.txt").write_text("kept")
    stale, fresh = tmp_path / "armopt-cc-old", tmp_path / "armopt-cc-new"  # a killed compile's, a running one's
    for work in (stale, fresh):
        work.mkdir()
    os.utime(stale, (1000, 1000))
    compiled._prune(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["armopt-cc-new", "armopt-stage-4.so", "armopt-stage-5.so", "unrelated.txt"]


@needs_cc
def test_the_audits_compiled_local_errors_are_the_interpreted_ones(tmp_path, monkeypatch):
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path))
    from armopt import audit, solve

    problem = make_problem(transcription={"intervals": 12, "refine": False, "jit": False}, search={"mode": "local"})
    plan = solve(problem)  # nothing compiled: jit false
    assert not plan.jit and not list(tmp_path.glob("armopt-stage-*.so"))
    audit._mapped_errors.cache_clear()  # compiled here, into this test's cache folder
    before = set(tmp_path.glob("armopt-stage-*.so"))
    plain = audit.local_errors(problem.arm, plan.trajectory, compile=False)
    fast = audit.local_errors(problem.arm, plan.trajectory, compile=True)
    assert len(set(tmp_path.glob("armopt-stage-*.so")) - before) == 1  # the integrator's own library
    for a, b in zip(plain, fast):
        assert np.array_equal(a, b)


@needs_cc
def test_the_compiled_replay_is_the_interpreted_one(tmp_path, monkeypatch):
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path))
    from armopt import integrate, solve

    problem = make_problem(transcription={"intervals": 12, "refine": False, "jit": False}, search={"mode": "local"})
    plan = solve(problem)
    times = np.linspace(0.0, plan.duration, 201)
    x0 = plan.trajectory.state(np.array([0.0]))[0]
    integrate._rollout.cache_clear()
    before = set(tmp_path.glob("armopt-stage-*.so"))
    plain = integrate.integrate_torques(problem.arm, x0, times, plan.trajectory.torque, compile=False)
    fast = integrate.integrate_torques(problem.arm, x0, times, plan.trajectory.torque, compile=True)
    assert len(set(tmp_path.glob("armopt-stage-*.so")) - before) == 1
    assert np.array_equal(plain, fast)


@needs_cc
@pytest.mark.parametrize("damage", ["truncated", "no record"])
def test_a_damaged_library_is_compiled_again_never_loaded(tmp_path, monkeypatch, damage):
    """A library cut short (a full disk, a crash mid-write) would crash the
    process that maps it: its record does not match, so it is compiled again."""
    functions = _stage_functions(make_problem(limits={"angles": [[-4, 4], [-5, 5]]}))
    code = compiled.source(functions)
    target = compiled.library_path(functions, tmp_path)
    compiled._compile(code, target)  # compiled, not loaded by this process
    assert compiled._intact(target)
    if damage == "truncated":
        with open(target, "r+b") as library:
            library.truncate(4096)
    else:
        compiled._record(target).unlink()
    assert not compiled._intact(target)
    calls = []
    real = compiled._compile
    monkeypatch.setattr(compiled, "_compile", lambda code, target: calls.append(target) or real(code, target))
    loaded = compiled.compiled(functions, tmp_path)
    assert calls == [target] and loaded is not None and compiled._intact(target)
    args = [np.ones(functions[0].size_in(i)) for i in range(functions[0].n_in())]
    assert np.array_equal(np.asarray(loaded[0].call(args)[1]), np.asarray(functions[0].call(args)[1]))


def test_a_cache_folder_that_cannot_be_named_is_none(monkeypatch):
    monkeypatch.delenv("ARMOPT_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # no home folder to anchor it
    assert compiled.cache_dir() is None and not compiled.available()
    monkeypatch.setenv("XDG_CACHE_HOME", "/somewhere/cache")
    assert compiled.cache_dir() == __import__("pathlib").Path("/somewhere/cache/armopt")


@needs_cc
def test_a_read_only_cache_is_read(tmp_path, monkeypatch):
    functions = _stage_functions(make_problem())
    assert compiled.compiled(functions, tmp_path) is not None
    monkeypatch.setattr(os, "utime", lambda *a, **k: (_ for _ in ()).throw(PermissionError("read-only")))
    monkeypatch.setattr(compiled, "_compile", lambda code, target: pytest.fail("compiled again"))
    assert compiled.compiled(functions, tmp_path) is not None


def test_auto_does_not_compile_where_the_cache_cannot_be_written(tmp_path, monkeypatch):
    """Else every build would compile into a temporary folder (0.3 s each)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(locked / "armopt"))
    compiled._writable.cache_clear()
    monkeypatch.setattr(os, "access", lambda path, mode: not str(path).startswith(str(locked)))
    assert not compiled.available() and not compiles(make_problem())
    compiled._writable.cache_clear()


@needs_cc
def test_one_function_is_looked_up_once_a_process_and_cache_folder(tmp_path, monkeypatch):
    """The audit maps one interval's kernel over every mesh size it meets: the
    library is looked up (its key made from the function) once, not per size."""
    import casadi as ca

    monkeypatch.setattr(compiled, "_ONE", {})
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path / "a"))
    x = ca.SX.sym("x", 3)
    f = ca.Function("one_test", [x], [ca.sin(x) * x[0] + ca.sum1(x)])
    calls = []
    real = compiled.compiled
    monkeypatch.setattr(compiled, "compiled", lambda functions, folder=None: calls.append(folder) or real(functions, folder))
    first, second = compiled.one(f), compiled.one(f)
    assert len(calls) == 1 and first is second and first is not f
    args = np.array([0.3, -1.2, 2.0])
    assert np.array_equal(np.asarray(first(args)), np.asarray(f(args)))
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path / "b"))  # another cache folder is looked up in its own right
    compiled.one(f)
    assert len(calls) == 2 and list((tmp_path / "b").glob("armopt-stage-*.so"))
    # A function that could not be compiled is not remembered as such: asked again once it can be.
    monkeypatch.setenv("ARMOPT_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setattr(compiled, "_FAILED", {})
    monkeypatch.setenv("CC", "false")
    with pytest.warns(UserWarning, match="false failed"):
        assert compiled.one(f) is f
    monkeypatch.delenv("CC")
    monkeypatch.setattr(compiled, "_FAILED", {})
    again = compiled.one(f)
    assert again is not f and np.array_equal(np.asarray(again(args)), np.asarray(f(args)))
