"""The NLP's hand-assembled derivatives (and rows and objective) against CasADi's own differentiation,
in both solvers' forms (IPOPT: upper-triangle Hessian; fatrop: the whole Hessian
beside the Lagrangian's gradient, on the stage-wise layout)."""

import dataclasses

import numpy as np
import pytest

from armopt import nlp
from armopt.planner import candidate_guesses, solve, structure_of
from armopt.run import run

from conftest import make_problem

CASES = {
    # Hermite-Simpson's form pinned (auto's depends on the machine's compiler): compressed here, separated below
    "hermite-simpson": {"transcription": {"method": "hermite-simpson", "intervals": 6, "form": "compressed"}},
    "trapezoidal": {"transcription": {"method": "trapezoidal", "intervals": 7}},
    "radau": {"transcription": {"method": "radau", "intervals": 5, "degree": 3}},
    "free+limits": {
        "duration": {"free": True, "min": 0.5, "max": 2.0},
        "cost": {"effort": 1.0, "time": 3.0},
        "limits": {"torque": [30, 30], "velocity": [8, 8], "elbow": [-3.0, 3.0]},
        "transcription": {"method": "hermite-simpson", "intervals": 6, "form": "compressed"},
    },
    "explicit hermite-simpson": {"transcription": {"method": "hermite-simpson", "intervals": 6, "dynamics": "explicit", "form": "compressed"}},
    # a local solve takes Hermite-Simpson compressed (armopt.localsolve.compressed): the other forms too
    "separated hermite-simpson, free+limits": {
        "duration": {"free": True, "min": 0.5, "max": 2.0},
        "cost": {"effort": 1.0, "time": 3.0},
        "limits": {"torque": [30, 30], "velocity": [8, 8], "elbow": [-3.0, 3.0]},
        "transcription": {"method": "hermite-simpson", "intervals": 6, "form": "separated"},
    },
    "implicit hermite-simpson, compressed": {"transcription": {"method": "hermite-simpson", "intervals": 6, "dynamics": "implicit",
                                                               "form": "compressed"}},
    "explicit radau, free": {
        "transcription": {"method": "radau", "intervals": 4, "dynamics": "explicit"},
        "duration": {"free": True, "min": 0.5, "max": 2.0},
        "cost": {"effort": 1.0, "time": 3.0},
    },
    "obstacles, relative": {
        "arm": {"actuation": "relative"},
        "obstacles": [{"center": [0.3, 0.45], "radius": 0.2}, {"center": [-1.0, -1.0], "radius": 0.3}],
        "transcription": {"method": "radau", "intervals": 4, "degree": 2},
        "collision": "end-effector",
    },
    "whole arm: circle, box, wall": {
        "arm": {"link_radius": [0.05, 0.03]},
        "obstacles": [
            {"center": [0.1, 0.5], "radius": 0.1},
            {"shape": "box", "center": [1.3, 0.6], "size": [0.3, 0.2], "angle": 0.4},
            {"shape": "wall", "point": [0.0, -1.1], "normal": [0.1, 1.0]},
        ],
        "transcription": {"method": "hermite-simpson", "intervals": 6, "form": "compressed"},
    },
    "whole arm, separated": {
        "arm": {"link_radius": [0.05, 0.03]},
        "obstacles": [{"center": [0.1, 0.5], "radius": 0.1}, {"shape": "box", "center": [1.3, 0.6], "size": [0.3, 0.2], "angle": 0.4}],
        "transcription": {"method": "hermite-simpson", "intervals": 6, "form": "separated"},
    },
    "whole arm, trapezoidal, free": {
        "obstacles": [{"center": [0.1, 0.5], "radius": 0.1}, {"shape": "box", "center": [-1.0, -0.6], "size": [0.4, 0.2]}],
        "duration": {"free": True, "min": 0.5, "max": 2.0},
        "cost": {"effort": 1.0, "time": 3.0},
        "transcription": {"method": "trapezoidal", "intervals": 5},
    },
    "end effector: box, wall; radau": {
        "obstacles": [{"shape": "box", "center": [1.3, 0.6], "size": [0.3, 0.2]}, {"shape": "wall", "point": [0.0, -1.1], "normal": [0.0, 1.0]}],
        "collision": "end-effector",
        "transcription": {"method": "radau", "intervals": 4, "degree": 3},
    },
}


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_assembled_derivatives_equal_casadis(case, solver):
    changes = dict(CASES[case])
    changes.setdefault("transcription", {"method": "hermite-simpson", "intervals": 6})
    problem = make_problem(**changes)
    structure = structure_of(problem, solver)
    ours = nlp.build(structure)
    reference = nlp.build(dataclasses.replace(structure, expand=True))
    guess = candidate_guesses(problem, 1)[0]
    rng = np.random.default_rng(3)
    x = ours.guess_vector(problem, guess) + 0.1 * rng.normal(size=ours.nx)
    p = ours.pack(problem, guess.winding, guess.duration)
    lam_g = rng.normal(size=len(ours.lbg))
    # nlp_f and nlp_g: the rows and the objective armopt puts in the solver's function cache
    for name, args in (("nlp_f", (x, p)), ("nlp_g", (x, p)), ("nlp_grad_f", (x, p)), ("nlp_jac_g", (x, p)), ("nlp_hess_l", (x, p, 0.7, lam_g))):
        mine = [np.asarray(v.full()) for v in ours.solver.get_function(name).call(list(args))]
        theirs = [np.asarray(v.full()) for v in reference.solver.get_function(name).call(list(args))]
        for a, b in zip(mine, theirs):
            if name == "nlp_hess_l" and solver == "ipopt":  # both upper triangles of the same symmetric matrix
                a, b = np.triu(a + a.T - np.diag(np.diag(a))), np.triu(b + b.T - np.diag(np.diag(b)))
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * (1 + np.abs(b).max()), err_msg=name)
    assert ours.bounds(problem)[0].shape == (ours.nx,)


@pytest.mark.skipif(not nlp.has_compiler(), reason="no C compiler for jit")
@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_compiled_functions_give_the_same_derivatives_and_solve(solver):
    """``jit`` compiles the same per-stage functions to C: every derivative and
    the solve itself (iterations, cost, trajectory) match the interpreted ones."""
    problem = make_problem(
        transcription={"method": "hermite-simpson", "intervals": 6},
        obstacles=[{"center": [0.1, 0.5], "radius": 0.1}, {"shape": "box", "center": [1.3, 0.6], "size": [0.3, 0.2]}],
        limits={"torque": [60, 60]},
    )
    structure = structure_of(problem, solver)
    interpreted = nlp.build(dataclasses.replace(structure, jit=False))
    compiled = nlp.build(dataclasses.replace(structure, jit=True))
    guess = candidate_guesses(problem, 1)[0]
    rng = np.random.default_rng(5)
    x = interpreted.guess_vector(problem, guess) + 0.1 * rng.normal(size=interpreted.nx)
    p = interpreted.pack(problem, guess.winding, guess.duration)
    lam_g = rng.normal(size=len(interpreted.lbg))
    for name, args in (("nlp_g", (x, p)), ("nlp_grad_f", (x, p)), ("nlp_jac_g", (x, p)), ("nlp_hess_l", (x, p, 0.7, lam_g))):
        mine = [np.asarray(v.full()) for v in compiled.solver.get_function(name).call(list(args))]
        theirs = [np.asarray(v.full()) for v in interpreted.solver.get_function(name).call(list(args))]
        for a, b in zip(mine, theirs):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * (1 + np.abs(b).max()), err_msg=name)
    lbx, ubx = interpreted.bounds(problem)
    x0 = interpreted.guess_vector(problem, guess)
    one, two = (run(b, p, lbx, ubx, x0) for b in (interpreted, compiled))
    assert one.status == two.status == "optimal" and one.iterations == two.iterations
    assert two.f == pytest.approx(one.f, rel=1e-10)
    np.testing.assert_allclose(two.x, one.x, rtol=1e-7, atol=1e-8)


@pytest.mark.skipif(not nlp.has_compiler(), reason="no C compiler for jit")
def test_compiling_leaves_no_files_behind(tmp_path, monkeypatch):
    """CasADi writes the C source and objects into the working folder unless told
    otherwise, and removes them only when a function is destroyed (which batch
    workers never do). A build keeps them in a folder of its own and removes it."""
    import glob
    import os
    import tempfile

    monkeypatch.chdir(tmp_path)
    # A temporary folder of this test's own, so other processes' builds do not count.
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    problem = make_problem(transcription={"method": "trapezoidal", "intervals": 5})
    built = nlp.build(dataclasses.replace(structure_of(problem, "ipopt"), jit=True))
    assert built.solver is not None
    assert sorted(os.listdir(tmp_path)) == ["tmp"]
    assert glob.glob(os.path.join(tempfile.gettempdir(), "armopt-jit-*")) == []
    assert tempfile.gettempdir() == str(scratch)


FORM_CASES = {
    "basic reach": {},
    "free duration, limits": {
        "duration": {"free": True, "min": 0.5, "max": 2.0},
        "cost": {"effort": 1.0, "time": 3.0},
        "limits": {"torque": [30, 30], "velocity": [8, 8], "elbow": [-3.0, 3.0]},
    },
    "whole arm, two obstacles": {
        "obstacles": [{"center": [0.1, 0.5], "radius": 0.1}, {"shape": "box", "center": [1.3, 0.6], "size": [0.3, 0.2]}],
    },
    "implicit dynamics": {"transcription": {"dynamics": "implicit"}},
    # limits that bind at the optimum (the separated form also bounds its midpoint
    # state variables; the compressed one holds them through the dense rows alone)
    "elbow range, binding": {"limits": {"elbow": [0.8, 2.2]}},
    "elbow range, binding, implicit": {"limits": {"elbow": [0.8, 2.2]}, "transcription": {"dynamics": "implicit"}},
    "joint ranges, binding": {"limits": {"angles": [[-1.35, 1.4], [-1.0, 2.8]]}},
}


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
@pytest.mark.parametrize("case", FORM_CASES, ids=list(FORM_CASES))
def test_hermite_simpson_compressed_and_separated_are_the_same_nlp(case, solver):
    """The compressed form (midpoint states the Hermite cubic's expressions) and
    the separated one (variables held to it by rows) are one NLP in two sets of
    variables: from the same guess, the same optimum, the same polynomial
    trajectory; the compressed one has 4 variables and 4 rows an interval fewer."""
    changes = dict(FORM_CASES[case])
    transcription = {"intervals": 20, "refine": False, **changes.pop("transcription", {})}
    unbounded = make_problem(**{k: v for k, v in changes.items() if k != "limits"}, transcription=transcription)
    plans, sizes = {}, {}
    for form in ("compressed", "separated"):
        problem = make_problem(**changes, transcription={**transcription, "form": form})
        built = nlp.build(structure_of(problem, solver))
        assert built.structure.compressed == (form == "compressed")
        lbx, ubx = built.bounds(problem)
        guess = candidate_guesses(problem, 1)[0]
        p = built.pack(problem, guess.winding, guess.duration)
        outcome = run(built, p, lbx, ubx, built.guess_vector(problem, guess))
        assert outcome.status == "optimal", (form, outcome.message)
        duration = built.duration(problem, outcome.x)
        plans[form] = (outcome.f, built.trajectory(outcome.x, p, duration), duration)
        sizes[form] = (built.nx, len(built.lbg))
    (f1, one, d1), (f2, two, d2) = plans["compressed"], plans["separated"]
    assert f1 == pytest.approx(f2, rel=1e-8) and d1 == pytest.approx(d2, rel=1e-7)
    if "binding" in case:  # the limits shape the optimum: dearer than without them
        assert f2 > 1.01 * solve(unbounded, mode="local").cost
    t = np.linspace(0.0, d1, 97)
    np.testing.assert_allclose(one.state(t), two.state(t), atol=1e-6)
    np.testing.assert_allclose(one.torque(t), two.torque(t), atol=1e-5 * (1 + np.abs(two.torque(t)).max()))
    assert sizes["separated"][0] - sizes["compressed"][0] == 4 * 20
    assert sizes["separated"][1] - sizes["compressed"][1] == 4 * 20
