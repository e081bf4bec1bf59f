"""fatrop beside IPOPT: same optimum, accepted stage structure, fallback."""

import numpy as np
import pytest

import armopt
from armopt import nlp
from armopt.planner import solve, structure_of

from conftest import PROBLEMS, make_problem


@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_both_solvers_reach_the_same_optimum(path, capfd):
    problem = armopt.load_problem(path)
    ipopt = solve(problem, solver="ipopt", starts=1)
    fatrop = solve(problem, solver="fatrop", starts=1)
    assert ipopt.success and fatrop.success, (ipopt.message, fatrop.message)
    assert fatrop.fallback is None, fatrop.fallback
    assert fatrop.cost == pytest.approx(ipopt.cost, rel=1e-7)
    np.testing.assert_allclose(fatrop.q, ipopt.q, atol=1e-5)
    np.testing.assert_allclose(fatrop.tau, ipopt.tau, atol=1e-4 * (1 + np.abs(ipopt.tau).max()))
    # fatrop's structure detection accepted the stage-wise layout without complaint.
    err = capfd.readouterr().err
    assert "Structure detection error" not in err and "WARNING" not in err, err


@pytest.mark.parametrize("method", ["trapezoidal", "hermite-simpson", "radau"])
def test_stage_structure_is_detected_for_every_scheme(method, capfd):
    problem = make_problem(transcription={"method": method, "intervals": 12}, duration={"free": True, "min": 0.5, "max": 2})
    nlp.build.cache_clear()
    built = nlp.build(structure_of(problem, "fatrop"))
    err = capfd.readouterr().err
    assert "Structure detection error" not in err and "WARNING" not in err, err
    assert built.solver is not None


def test_fatrop_failure_falls_back_to_ipopt():
    problem = make_problem()
    plan = solve(problem, solver="fatrop", solver_options={"max_iter": 1})
    assert plan.success and plan.solver == "ipopt"
    assert plan.fallback and "fatrop" in plan.fallback
    reference = solve(problem, solver="ipopt")
    assert plan.cost == pytest.approx(reference.cost, rel=1e-9)
