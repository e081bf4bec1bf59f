"""fatrop beside IPOPT: same optimum, accepted stage structure, fallback."""

import numpy as np
import pytest

import armopt
from armopt import nlp, phases
from armopt.planner import solve, structure_of

from conftest import PROBLEMS, make_problem


#: From one guess the two solvers can end in different local optima where the
#: landscape is rugged near it: swing_up.yaml's 60 intervals, its local solve's
#: guess, 24.28 on IPOPT and 23.68 on fatrop (each an optimum; the search exists
#: for such problems). The other bundled problems have one optimum near their guess.
ONE_OPTIMUM_NEAR_THE_GUESS = [p for p in PROBLEMS if p.stem != "swing_up"]


@pytest.mark.parametrize("path", ONE_OPTIMUM_NEAR_THE_GUESS, ids=[p.stem for p in ONE_OPTIMUM_NEAR_THE_GUESS])
def test_both_solvers_reach_the_same_optimum(path, capfd):
    problem = armopt.load_problem(path)
    if phases.active(problem):  # via points and goals: fatrop asked for is an input error (docs/phases.md)
        with pytest.raises(armopt.ProblemError, match="solver fatrop"):
            solve(problem, solver="fatrop", starts=1)
        return
    ipopt = solve(problem, solver="ipopt", starts=1)
    fatrop = solve(problem, solver="fatrop", starts=1)
    assert ipopt.success and fatrop.success, (ipopt.message, fatrop.message)
    assert fatrop.fallback is None, fatrop.fallback
    assert fatrop.cost == pytest.approx(ipopt.cost, rel=1e-8)  # the figure; measured <= 1.5e-9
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


def test_fatrop_says_why_it_stopped():
    # fatrop's return code (and CasADi's unified status) only says success or
    # not: the reason is its return flag. The iteration limit is not an error,
    # and a torque limit too weak to hold the arm is not the iteration limit.
    from armopt.localsolve import LocalSolve
    from armopt.searchspace import candidate_guesses

    problem = make_problem()
    guess = candidate_guesses(problem, 1)
    capped = LocalSolve(problem, structure_of(problem, "fatrop", (("max_iter", 2),))).solve_guesses(guess, 1)[0]
    assert capped.status == "max-iterations", capped.message
    assert "MaxIterExceeded" in capped.message
    free = LocalSolve(problem, structure_of(problem, "fatrop")).solve_guesses(guess, 1)[0]
    assert free.status == "optimal" and free.iterations > capped.iterations
    weak = make_problem(limits={"torque": [1.0, 1.0]})
    stuck = LocalSolve(weak, structure_of(weak, "fatrop")).solve_guesses(candidate_guesses(weak, 1), 1)[0]
    assert stuck.status not in ("max-iterations", "optimal", "acceptable"), stuck.message
    assert stuck.iterations < 500  # it stopped by itself, before the structure's limit


def test_a_solver_that_throws_says_why_not_where():
    # CasADi's error names its call chain first and the cause last: the cause is the message.
    plan = solve(make_problem(), solver="fatrop", solver_options={"kappa_mu": 0.1}, mode="local")
    assert plan.success and plan.solver == "ipopt"
    assert "Fatrop option not supported: kappa_mu" in plan.fallback
    assert "Function::call" not in plan.fallback and ".cpp" not in plan.fallback


def test_a_fatrop_plan_that_fails_its_audit_is_solved_again_with_ipopt():
    """In a batch (reuse), auto takes fatrop; on the goal map's goal (-0.8, 0.6)
    with the elbow negative it lands where no mesh makes the plan accurate (a
    cost of 5298, audit: inaccurate); IPOPT, from the same guess, finds the
    plan a one-off solve finds."""
    from conftest import make_problem

    # (measured on the separated form; compressed, fatrop's plan from that guess is accurate)
    problem = make_problem(goal={"xy": [-0.8, 0.6], "elbow": "negative"}, search={"mode": "local"},
                           transcription={"form": "separated"})
    alone = solve(problem)
    batch = solve(problem, reuse=True)
    assert alone.success and alone.solver == "ipopt"
    assert batch.success and batch.cost == pytest.approx(alone.cost, rel=1e-9)
    assert batch.fallback.startswith("fatrop's plan failed (inaccurate")
    assert not solve(problem, reuse=True, solver="fatrop").success  # asked for by name: fatrop's answer stands


def test_auto_picks_the_solver_measured_faster():
    from armopt.planner import choose_solver

    reach = make_problem()
    assert choose_solver(reach) == "ipopt"  # one solve: IPOPT's short construction wins
    assert choose_solver(reach, reuse=True) == "fatrop"  # a batch repays fatrop's
    assert choose_solver(reach, starts=3) == "fatrop"
    assert choose_solver(make_problem(transcription={"intervals": 150}), reuse=True) == "ipopt"
    free = make_problem(duration={"free": True, "min": 0.5, "max": 2.0})
    assert choose_solver(free, starts=6) == "ipopt"  # held durations need equal bounds
    assert choose_solver(make_problem(transcription={"solver": "fatrop"})) == "fatrop"
    assert choose_solver(reach, "ipopt", reuse=True) == "ipopt"
    # A keep-out for the tip only: both sides of it are open, so the local
    # multi-start runs several starts (with the whole arm, link 1 by the base
    # leaves one side, and one start goes to IPOPT).
    obstacle = solve(
        make_problem(duration=1.2, obstacles=[{"center": [0.1, 0.5], "radius": 0.1}], collision="end-effector"), mode="local"
    )
    assert len(obstacle.starts) > 1
    assert obstacle.solver == "fatrop" and obstacle.success


@pytest.mark.parametrize("method, degree", [("hermite-simpson", None), ("radau", 3)])
def test_bench_scaling_compares_the_same_optimum(method, degree):
    from armopt import bench

    (row,) = bench.scaling((8,), repeats=1, method=method, degree=degree)
    assert row["ipopt_iterations"] > 0 and row["fatrop_iterations"] > 0
    assert abs(row["ipopt_cost"] - row["fatrop_cost"]) <= 1e-8 * abs(row["ipopt_cost"])


def test_fatrop_breakdown_accounts_for_the_solve():
    from armopt import bench

    parts = bench.fatrop_breakdown(intervals=8, repeats=1)
    parts.pop("solve")
    assert parts.pop("iterations") > 0
    # The statistics do not overlap: each part, and the rest that none of them
    # covers, is a non-negative share of the solve.
    assert all(v >= 0 for v in parts.values()), parts


def test_opti_reference_is_the_same_reach():
    """The bench's plain-Opti reference solves the same problem: both solvers
    agree, and refining its mesh approaches armopt's optimum (110.98635...)."""
    from armopt import bench

    converged = solve(bench.problem("radau", 20, 3)).cost
    errors = []
    for N in (8, 16):
        (row,) = bench.opti_scaling((N,))
        assert abs(row["ipopt_cost"] - row["fatrop_cost"]) <= 1e-8 * row["ipopt_cost"]
        errors.append(row["ipopt_cost"] - converged)
    # its cost error is second order in h (measured ratio 0.250 from N = 8 to 16)
    assert 0.2 < errors[1] / errors[0] < 0.3


def test_bench_goals_are_a_fixed_reachable_draw():
    from armopt import bench

    first, again = bench.goals(), bench.goals()
    assert first == again and len(first) == 10  # runs compare the same reaches
    radii = np.hypot(*np.array(first).T)
    assert np.all((radii >= 0.5) & (radii <= 1.8))
    (row,) = bench.speedup_over_goals((6,), count=2, repeats=1)
    assert row["min"] > 0 and row["min"] <= row["median"] <= row["max"]
