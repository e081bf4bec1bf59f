"""Functions called through CasADi's function buffers give a plain call's numbers, bit for bit."""

import casadi as ca
import numpy as np
import pytest

from armopt import Arm, audit, bench, dynamics, localsolve, nlp, searchspace
from armopt.buffers import Buffered


def test_matrix_arguments_and_results_keep_casadi_order():
    a, b = ca.SX.sym("a", 2, 3), ca.SX.sym("b", 3)
    f = ca.Function("f", [a, b], [ca.mtimes(a, b), a.T, ca.sum1(ca.sum2(a))])
    A, B = np.arange(6.0).reshape(2, 3) + 0.5, np.array([1.0, -2.0, 3.0])
    got = Buffered(f)(A, B)
    want = [np.asarray(v) for v in f(A, B)]
    assert [g.shape for g in got] == [w.shape for w in want] == [(2, 1), (3, 2), (1, 1)]
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    # A transposed view is read by its values, not its memory.
    assert np.array_equal(Buffered(f)(np.asfortranarray(A), B)[1], want[1])


def test_a_column_fills_a_mapped_functions_shared_argument_and_sizes_are_checked():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    mapped = ca.Function("g", [x, p], [x * p[0] + p[1]]).map(4)
    X, P = np.arange(8.0).reshape(4, 2).T, np.array([2.0, -1.0])
    assert np.array_equal(Buffered(mapped)(X, P)[0], np.asarray(mapped(X, P)))
    with pytest.raises(ValueError, match="8 entries expected"):
        Buffered(mapped)(np.zeros(5), P)
    with pytest.raises(TypeError):
        Buffered(mapped)(X)


def test_sparse_functions_are_refused():
    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match="not dense"):
        Buffered(ca.Function("h", [x], [ca.diag(x)]))


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_the_solver_through_its_buffer_is_the_plain_call(solver):
    pr = bench.problem(solver=solver)
    built = nlp.build(localsolve.structure_of(pr, solver=solver))
    lbx, ubx = built.bounds(pr)
    guess = searchspace.candidate_guesses(pr)[0]
    x0, p = built.guess_vector(pr, guess), built.pack(pr, guess.winding, pr.duration.value)
    plain = built.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=built.lbg, ubg=built.ubg)
    plain_stats = built.solver.stats()
    buffered = built.solve_call.call(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=built.lbg, ubg=built.ubg)
    stats = built.solve_call.stats()
    assert np.array_equal(buffered["x"], np.asarray(plain["x"]))
    assert buffered["f"][0, 0] == float(plain["f"])
    assert stats["iter_count"] == plain_stats["iter_count"] > 0
    assert stats["return_status"] == plain_stats["return_status"]


def test_the_audit_kernel_through_its_buffer_is_the_plain_call():
    from armopt import solve

    plan = solve(bench.problem(), mode="local")
    state, torque = plan.trajectory.state_poly, plan.trajectory.torque_poly
    N = len(state.breaks) - 1
    args = (state.coeffs.reshape(N, -1).T, torque.coeffs.reshape(N, -1).T, np.diff(state.breaks), plan.problem.arm.parameters)
    kernel = audit._mapped_errors(plan.problem.arm.actuation, state.coeffs.shape[1] - 1, torque.coeffs.shape[1] - 1, 8, audit.RK4_STEPS, N)
    plain = np.asarray(kernel.function(args[0], args[1], args[2][None, :], args[3]))
    assert np.array_equal(kernel(*args)[0], plain)
    assert np.all(plain[:2] > 0)


def test_the_arms_forward_kinematics_through_its_buffer_is_the_plain_call():
    arm = Arm(lengths=(0.7, 1.3), masses=(1.0, 2.0), payload=(0.5, 0.01))
    for q in np.random.default_rng(3).normal(0.0, 3.0, (200, 2)):
        got = arm.fk(q)
        assert got.shape == (2,) and np.array_equal(got, np.asarray(dynamics.fk(q, arm.parameters)).ravel())
    assert np.array_equal(arm.fk([0.3, 1.1]), arm.fk_many([[0.3, 1.1]])[0])  # a list, and the column-wise call


def test_threads_each_evaluate_in_their_own_buffer():
    """A dask worker may run problems in threads of one process: concurrent
    evaluations of one Buffered must not share its memory."""
    from concurrent.futures import ThreadPoolExecutor

    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    solver = ca.nlpsol("s", "ipopt", {"x": x, "p": p, "f": (x - p) ** 4 + ca.sin(x)}, {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})
    buffered = Buffered(solver)
    targets = np.linspace(-3.0, 3.0, 24)
    alone = [buffered.call(x0=0.0, p=t)["x"][0, 0] for t in targets]

    def solve(t):
        result = buffered.call(x0=0.0, p=t)["x"][0, 0]
        return result, buffered.stats()["return_status"]

    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(solve, np.tile(targets, 4)))
    assert [r for r, _ in together] == alone * 4
    assert {s for _, s in together} == {"Solve_Succeeded"}
