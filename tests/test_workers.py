"""The forked worker pool (armopt.workers.fork_map) that runs the search's
starts and polishes: results in order, a bound in time on every item, a
crashed worker replaced, and nothing left running."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from armopt import workers
from armopt.workers import fork_map


def _square(x):
    return x * x


def test_results_come_back_in_order_from_several_workers():
    items = list(range(23))
    assert fork_map(_square, items, 2) == [x * x for x in items]
    assert fork_map(_square, items, 1) == [x * x for x in items]  # here, in this process


def test_the_workers_inherit_unpicklable_work_and_return_what_pickles():
    lock = __import__("threading").Lock()  # cannot be pickled: the items never are
    items = [(lock, k) for k in range(4)]
    pids = fork_map(lambda item: (item[1], os.getpid()), items, 2)
    assert [k for k, _ in pids] == [0, 1, 2, 3]
    assert all(pid != os.getpid() for _, pid in pids)


def _sleepy(seconds):
    time.sleep(seconds)
    return seconds


def test_an_item_past_the_limit_is_stopped_and_the_rest_run():
    started = time.monotonic()
    out = fork_map(_sleepy, [0.0, 30.0, 0.0, 0.0], 2, limit_s=1.0, timed_out=lambda item, limit: ("stopped", item, limit))
    assert out == [0.0, ("stopped", 30.0, 1.0), 0.0, 0.0]
    assert time.monotonic() - started < 10.0  # the 30 s item did not run out


def _crash(x):
    if x == 1:
        os._exit(3)  # a solver that takes its process down
    return x


def test_a_crashed_worker_is_replaced_and_its_item_reported():
    out = fork_map(_crash, [0, 1, 2, 3], 2, timed_out=lambda item, limit: ("lost", item, limit))
    assert out == [0, ("lost", 1, None), 2, 3]


def _fails(x):
    raise ValueError(f"bad item {x}")


def test_an_exception_in_a_worker_is_raised_here():
    with pytest.raises(RuntimeError, match="ValueError: bad item"):
        fork_map(_fails, [1, 2], 2)


def test_no_worker_outlives_the_map():
    import psutil

    before = {p.pid for p in psutil.Process().children()}
    pids = fork_map(lambda x: os.getpid(), list(range(8)), 2)
    assert set(pids) and not set(pids) & before
    alive = [p for p in psutil.Process().children() if p.pid in set(pids)]
    assert not alive  # each worker was stopped and reaped


@pytest.mark.parametrize("workers", [1, 2])
def test_until_stops_the_map_and_leaves_the_rest_unfinished(workers):
    started = time.monotonic()
    out = fork_map(_sleepy, [0.0, 30.0, 30.0, 30.0], workers, until=lambda index, result: index == 0)
    assert out[0] == 0.0 and out[2:] == [None, None]
    assert time.monotonic() - started < 10.0  # the 30 s items were stopped, or never begun
    assert out[1] is None


def _bound(_):
    return workers.BOUND_S


def test_a_worker_with_a_limit_says_so_and_one_without_does_not():
    """armopt.run solves fatrop in place only where the process is killed at a limit."""
    assert workers.BOUND_S is None
    assert fork_map(_bound, [0, 1], 2, limit_s=7.0, timed_out=lambda item, limit: None) == [7.0, 7.0]
    assert fork_map(_bound, [0, 1], 2) == [None, None]
    assert workers.BOUND_S is None  # the parent's own stays unset


# ---------------------------------------------------------------------- the fatrop servers (armopt.run)
def _fatrop_built(**options):
    from dataclasses import replace

    from armopt import nlp
    from armopt.localsolve import structure_of
    from conftest import make_problem

    problem = make_problem(transcription={"intervals": 10, "refine": False}, search={"mode": "local"})
    structure = replace(structure_of(problem, "fatrop"), options=tuple(sorted(options.items())))
    built = nlp.build(structure)
    guess = __import__("armopt.search", fromlist=["x"]).candidate_guesses(problem, 1)[0]
    lbx, ubx = built.bounds(problem)
    return built, built.pack(problem, guess.winding, guess.duration), lbx, ubx, built.guess_vector(problem, guess)


def test_a_fatrop_solve_runs_in_a_kept_server_and_gives_the_solve_here():
    from armopt import run

    built, p, lbx, ubx, x0 = _fatrop_built()
    here = run.run_here(built, p, lbx, ubx, x0)
    first = run.run(built, p, lbx, ubx, x0)
    pid = run._SERVERS[id(built)].pid
    second = run.run(built, p, lbx, ubx, x0)
    assert run._SERVERS[id(built)].pid == pid and pid != os.getpid()  # the same server, not this process
    for outcome in (first, second):
        assert outcome.status == here.status == "optimal" and outcome.iterations == here.iterations
        assert outcome.f == here.f and np.array_equal(outcome.x, here.x)


def test_a_fatrop_solve_past_its_limit_is_stopped_and_a_dead_server_replaced():
    from armopt import run

    built, p, lbx, ubx, x0 = _fatrop_built(max_wall_time=1e-4)
    outcome = run.run(built, p, lbx, ubx, x0)
    assert outcome.status == "time-limit" and id(built) not in run._SERVERS  # killed with its solve
    built, p, lbx, ubx, x0 = _fatrop_built()
    assert run.run(built, p, lbx, ubx, x0).status == "optimal"
    server = run._SERVERS[id(built)]
    os.kill(server.pid, signal.SIGKILL)  # a crash in the solver
    os.waitpid(server.pid, 0)
    lost = run.run(built, p, lbx, ubx, x0)
    assert lost.status == "error" and "without an answer" in lost.message
    assert run.run(built, p, lbx, ubx, x0).status == "optimal"  # a new server
    assert run._SERVERS[id(built)].pid != server.pid
