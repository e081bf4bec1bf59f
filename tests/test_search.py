"""The global search as optimisation: it finds better classes than a local solve,
its optima are distinct and sound, it respects the elbow range, it is
reproducible, and it runs the starts it is asked to."""

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import armopt
from armopt import search, searchspace
from armopt.audit import audit
from armopt.planner import solve
from armopt.run import SUCCESS

from conftest import ROOT, children, kill_and_find_orphans, make_problem

HORIZONTAL = ROOT / "problems" / "horizontal.yaml"


@pytest.fixture(scope="module")
def horizontal():
    return armopt.load_problem(HORIZONTAL)


@pytest.fixture(scope="module")
def horizontal_global(horizontal):
    return solve(horizontal)


def test_the_global_search_finds_a_cheaper_class_than_a_local_solve(horizontal, horizontal_global):
    local = solve(horizontal, mode="local")
    found = horizontal_global
    assert local.success and found.success
    # Measured: 75.59 in class (0, +1) against 108.69 in the nearest class.
    assert found.cost < 0.9 * local.cost
    assert found.winding != local.winding
    # The cheaper plan is a real motion: the torques replayed open loop land on the goal.
    assert found.audit.replay_error < 1e-3
    assert found.audit.max_violation <= 1e-9


def test_the_search_solves_hermite_simpson_separated_and_a_local_solve_compressed(horizontal, horizontal_global):
    """``transcription.form: auto`` (armopt.localsolve.compressed): the search's
    NLPs in the separated form its starts were tuned on, a local solve in the
    compressed one; a form asked for is kept by both."""
    from dataclasses import replace

    from armopt import compiled
    from armopt.localsolve import coarse_structure, structure_of

    assert horizontal.transcription.form == "auto"
    assert not horizontal_global.structure.compressed
    local = solve(horizontal, mode="local").structure
    assert local.compressed == local.jit  # compressed where the functions are compiled
    assert structure_of(horizontal).compressed == compiled.available() and not structure_of(horizontal, searching=True).compressed
    assert not structure_of(horizontal.with_changes(transcription=replace(horizontal.transcription, jit=False))).compressed
    asked = horizontal.with_changes(transcription=replace(horizontal.transcription, form="compressed"))
    assert structure_of(asked, searching=True).compressed
    # the screen takes the form of the search's own mesh
    assert coarse_structure(asked, structure_of(asked, searching=True)).compressed
    assert not coarse_structure(horizontal, structure_of(horizontal, searching=True)).compressed
    # the other schemes have one form: one structure whatever the mode
    radau = horizontal.with_changes(transcription=replace(horizontal.transcription, method="radau", degree=3))
    assert not structure_of(radau).compressed and structure_of(radau) == structure_of(radau, searching=True)


def test_the_distinct_optima_are_distinct_and_each_passes_the_audit(horizontal, horizontal_global):
    optima = [o for o in horizontal_global.search.optima if o.status in search.SUCCESS]
    assert len(optima) >= 2 and optima[0].verdict == "ok"
    assert optima[0].cost == pytest.approx(horizontal_global.cost, rel=1e-12)
    for i, a in enumerate(optima):
        for b in optima[i + 1 :]:
            assert a.winding != b.winding or abs(a.cost - b.cost) > 1e-6 * abs(a.cost)
        assert a.cost >= optima[0].cost
        goal = searchspace.goal_state(horizontal, np.array(a.winding) + np.array(searchspace.base_winding(horizontal)))
        check = audit(horizontal, a.trajectory, goal)
        # Each optimum reaches its own class's goal, its reported verdict is the
        # independent audit's, and it meets the dynamics on the problem's mesh
        # (only the plan, and up to 3 rivals within 30% of it, are then refined to
        # the tolerance, 1e-5 rad; the others keep the problem's mesh and are
        # "inaccurate" by it): to 1e-3 rad over an interval within twice the
        # plan's cost, and as a sanity bound 1e-2 beyond, since the discretisation
        # error grows with a motion's accelerations. Measured: 4.5e-6 for the plan,
        # 1.2e-4 to 1.6e-4 at 1.4x and 1.6x its cost, up to 6.8e-3 for the fast
        # motions at 4.3x that the search lists once it polishes 24 optima.
        np.testing.assert_allclose(a.trajectory.state([a.trajectory.duration])[0], goal, atol=1e-8)
        assert a.verdict == check.verdict, a
        assert check.local_error < (1e-3 if a.cost <= 2 * optima[0].cost else 1e-2), a


def test_a_plain_reach_whose_elbow_cannot_wind_is_one_local_solve_and_brute_force_agrees():
    # One fixed mesh for the search and the brute force, so their costs compare
    # (refined, each would get a mesh of its own). The elbow range leaves the
    # whole-arm turns (a, a) only, which are judged by their guesses.
    problem = make_problem(search={"mode": "global"}, limits={"elbow": [0.2, 3.0]}, transcription={"intervals": 20, "refine": False})
    plan = solve(problem)
    assert plan.search.reason.startswith("nothing to search")
    assert len(plan.starts) == 1
    # Every class within one turn per joint that the range allows and every
    # shape, solved locally: none is cheaper.
    k0 = searchspace.base_winding(problem)
    classes = searchspace.winding_classes(problem, turns=1, extra_rotation=None)
    assert len(classes) == 3 and all(b - a == k0[1] - k0[0] for a, b in classes)
    costs, converged = [], 0
    for winding in classes:
        for shape in searchspace.SHAPES:
            guess = searchspace._shaped(problem, 1.0, winding, shape, searchspace.DEFAULTS.amplitude)
            other = solve(problem, guess=guess, solver="ipopt")
            # On 20 intervals every optimum misses the 1e-5 rad tolerance, but one
            # whose interpolant is off by radians (15 rad, cost 49 < 111: seen) is
            # the mesh's artefact, not a motion of the arm: the audit tells them apart.
            converged += other.converged
            if other.converged and other.audit.local_error < 0.1:
                costs.append(other.cost)
    assert converged >= 10 and len(costs) >= 8
    assert min(costs) >= plan.cost * (1 - 1e-9)
    assert plan.winding == (0, 0) and k0 == searchspace.base_winding(problem)


def test_a_plain_reach_whose_elbow_may_wind_is_searched():
    problem = make_problem(search={"mode": "global"})
    assert "elbow may wind" in search.has_alternatives(problem)
    assert search.has_alternatives(make_problem(limits={"elbow": [0.2, 3.0]})) is None


def _wound_basic_reach():
    """The cheapest accurate local optimum of class (-1, -2) from three of its shaped starts. One
    start alone depends on the machine: on an AMD EPYC the straight one ends at 6091 (an
    optimum the mesh cannot make accurate) where the back-swings reach 105.07."""
    problem = make_problem()
    plans = [solve(problem, guess=searchspace._shaped(problem, 1.0, (-1, -2), shape, searchspace.DEFAULTS.amplitude), solver="ipopt")
             for shape in ("back-swing", "elbow back-swing", "late swing")]
    return min((p for p in plans if p.success), key=lambda p: p.cost, default=plans[0])


def test_the_basic_reach_has_a_cheaper_class_two_turns_out():
    """The basic reach's class (-1, -2) (the elbow wound once backwards) has an
    accurate optimum of 105.07, below the direct reach's 110.99."""
    direct, wound = solve(make_problem(search={"mode": "local"})), _wound_basic_reach()
    assert wound.success and direct.success and wound.audit.accurate
    assert wound.winding == (-1, -2) and wound.cost < direct.cost * 0.97


def test_the_basic_reach_default_finds_its_cheaper_class():
    """The default (global) search finds the class above; a local solve does not."""
    wound = _wound_basic_reach()
    default = solve(make_problem(search={"mode": "global"}))
    local = solve(make_problem(search={"mode": "local"}))
    assert default.success and default.audit.accurate and default.winding == (-1, -2)
    assert default.cost <= wound.cost * (1 + 1e-6)
    assert local.winding == (0, 0) and local.cost > default.cost * 1.03


def test_the_issues_example_reaches_its_best_plan_at_the_default_seed():
    """The issue's example (the basic arm, time weight 5, duration free in
    [0.3, 4] s) has its best plan, 20.2645 at N = 400, in class (0, -1), a swing
    back through the hanging pose. The default search reaches it within 1e-3
    (after its mesh refinement) with the shoulder back-swing from the window's
    long end among its late starts, screened with the first round's hops after
    their parents are chosen; a local solve does not."""
    problem = armopt.load_problem(ROOT / "bench" / "global" / "free_duration_example.yaml")
    best = json.loads((ROOT / "bench" / "global" / "reference.json").read_text())["problems"]["free_duration_example"]
    default = solve(problem)
    assert default.success and default.audit.accurate and default.winding == (0, -1)
    assert abs(default.cost - best["best_known_cost"]) <= 1e-3 * best["best_known_cost"]
    long_end = max(searchspace._durations(problem, searchspace.DEFAULTS.durations, searchspace.DEFAULTS.short_end))
    label = searchspace._label(long_end, np.array(searchspace.base_winding(problem)) + (0, -1), searchspace.base_winding(problem), "shoulder back-swing")
    late = [g.label for g in searchspace.late_guesses(problem)]
    assert label in late and label not in [g.label for g in searchspace.structured_guesses(problem)]
    # Screened after the first round's hops were drawn (no round-1 parent is a late
    # start) and before the second round's.
    ran = [g.label for g, _ in default.search.outcomes]
    first_late, last_late = ran.index(late[0]), max(ran.index(name) for name in late)
    first_round = [i for i, name in enumerate(ran) if " hop " in name and " of round " not in name]
    assert first_round and max(first_round) < first_late
    assert last_late < min(i for i, name in enumerate(ran) if " of round 2 " in name)
    local = solve(problem, mode="local")
    assert local.success and local.cost > 1.3 * default.cost


def test_the_elbow_range_excludes_classes_and_holds_densely():
    problem = make_problem(
        search={"mode": "global", "starts": 24},
        limits={"elbow": [0.1, 3.0], "torque": [60, 60]},
        transcription={"intervals": 30},
    )
    classes = searchspace.winding_classes(problem)
    assert classes
    for a, b in classes:
        goal = searchspace.goal_state(problem, (a, b))
        assert 0.1 <= goal[1] - goal[0] <= 3.0
    # b - a is fixed by the range: the elbow cannot wind.
    assert len({b - a for a, b in classes}) == 1
    plan = solve(problem)
    assert plan.success
    for guess, _ in plan.search.outcomes:
        assert guess.turns in classes
    theta = np.diff(plan.trajectory.state(plan.trajectory.sample(20))[:, :2], axis=1).ravel()
    assert theta.min() >= 0.1 - 1e-6 and theta.max() <= 3.0 + 1e-6


def test_guess_costs_are_the_effort_of_following_each_guess_by_inverse_dynamics_batched_or_not():
    """A start's cost to follow (searchspace.guess_costs, which ranks and prunes
    the starts) is the weighted effort of the torques that drive the arm along
    it, plus the time price of a free duration: checked against the inverse
    dynamics of armopt.dynamics.inverse_dynamics (mass matrix, bias and gravity
    assembled apart) on a fine grid. Batched, each guess's cost is the same
    number as alone, so the order of the starts does not depend on the batch."""
    import scipy.integrate

    from armopt import dynamics
    from armopt.searchspace import guess_costs, guess_motion

    problem = make_problem(duration={"free": True, "guess": 1.0, "min": 0.3, "max": 4.0}, cost={"time": 5.0})
    structured, late = searchspace.structured_and_late(problem)
    guesses = structured[:4] + late[:2] + searchspace.random_guesses(problem, 3, 7)
    costs = guess_costs(problem, guesses)
    assert costs == [guess_costs(problem, [g])[0] for g in guesses]  # bit for bit
    assert costs == [guess_costs(problem, guesses[::-1])[::-1][i] for i in range(len(guesses))]
    arm = problem.arm
    fine = guess_costs(problem, guesses, samples=1001)
    for guess, cost, exact in zip(guesses, costs, fine):
        t = np.linspace(0.0, guess.duration, 1001)
        q, qd, qdd = guess_motion(problem, guess, t)
        u = np.array([np.asarray(dynamics.inverse_dynamics(a, b, c, arm.parameters)).ravel() for a, b, c in zip(q, qd, qdd)])
        tau = np.linalg.solve(arm.actuation_matrix, u.T).T
        effort = scipy.integrate.simpson(np.sum(tau**2, axis=1), x=t)
        expected = problem.cost.effort * effort + problem.cost.time * guess.duration
        assert exact == pytest.approx(expected, rel=1e-9)  # the same rule on the same fine grid
        assert cost == pytest.approx(expected, rel=1e-3)  # the 41 samples the search takes
    assert len(set(costs)) == len(costs)  # distinct starts, distinct costs: no column mixed up


def test_a_class_pruned_by_its_guess_cost_keeps_its_straight_start_and_can_hold_the_best_plan():
    # A goal of the goal map where the cost to follow the guesses misranks the
    # classes: class (-1, -2)'s straight guess follows at over 10 times the
    # cheapest class's (class_prune), yet its optimum is the cheapest.
    problem = make_problem(goal={"xy": [-1.0, 1.2], "elbow": "positive"}, arm={"actuation": "absolute"}, search={"mode": "global"})
    d = searchspace.DEFAULTS
    durations = searchspace._durations(problem, d.durations, d.short_end)
    screened = searchspace.screened_classes(problem, d)
    kept = searchspace._classes_worth_trying(problem, screened, durations, d)
    pruned = [w for w in screened if w not in kept]
    k0 = np.array(searchspace.base_winding(problem))
    assert tuple(np.array((-1, -2)) + k0) in pruned
    starts = searchspace.structured_guesses(problem, d)
    straight = {g.turns for g in starts if g.label.endswith("straight")}
    assert set(screened) <= straight  # every screened class has its straight start
    assert all(g.label.endswith("straight") for g in starts if g.turns in pruned)  # and a pruned one that alone
    plan = solve(problem)
    assert plan.success and plan.winding == (-1, -2)
    found = [o for o in plan.search.optima if o.status in search.SUCCESS]  # on the problem's mesh, best first
    assert found[0].winding == (-1, -2)  # the plan, refined to the tolerance from this optimum
    # cheaper than anything found in the classes kept by guess cost, and than a local solve
    kept_costs = [o.cost for o in found if tuple(np.array(o.winding) + k0) in kept]
    assert kept_costs and found[0].cost < 0.6 * min(kept_costs)
    local = solve(problem, mode="local")
    assert local.success and plan.cost < 0.6 * local.cost


def test_the_same_seed_gives_the_same_plan(horizontal):
    first = solve(horizontal, starts=30, seed=4)
    again = solve(horizontal, starts=30, seed=4)
    assert first.cost == again.cost
    assert first.winding == again.winding
    np.testing.assert_array_equal(first.tau, again.tau)
    assert [g.label for g, _ in first.search.outcomes] == [g.label for g, _ in again.search.outcomes]


@pytest.mark.parametrize("count", [5, 90])
def test_starts_k_runs_exactly_k_starts(horizontal, count):
    plan = solve(horizontal, starts=count, seed=1)
    assert plan.search.starts_run == count
    assert len(plan.search.outcomes) == count
    labels = [g.label for g, _ in plan.search.outcomes]
    assert len(set(labels)) == count
    if count > len(searchspace.structured_guesses(horizontal)):
        assert any("random" in label for label in labels)


def test_k_beyond_the_defaults_count_runs_the_default_first_and_loses_none_of_its_optima(horizontal, horizontal_global):
    """K at least the default schedule's most: that schedule runs first, start
    for start, then the rest of the K; what the default refined is refined
    again, so each of its optima is among the K's (--starts 500 used to lose
    free_duration_example's best, crowded out of the refined set)."""
    structured, late = searchspace.structured_and_late(horizontal)
    k = search.default_most(structured, late) + 40
    plan = solve(horizontal, starts=k, seed=horizontal_global.search.seed)
    default = [g.label for g, _ in horizontal_global.search.outcomes]
    labels = [g.label for g, _ in plan.search.outcomes]
    assert plan.search.starts_run == k == len(labels) == len(set(labels))
    assert plan.search.core_starts == len(default) and labels[: len(default)] == default
    extra = labels[len(default):]
    assert any("beyond the default" in name for name in extra) and any(" hop " in name for name in extra)
    found = [o for o in plan.search.optima if o.status in SUCCESS]
    for o in horizontal_global.search.optima:
        if o.status in SUCCESS:
            assert any(f.winding == o.winding and abs(f.cost - o.cost) <= 1e-6 * max(1.0, abs(o.cost)) for f in found), o
    assert plan.cost <= horizontal_global.cost * (1 + 1e-9)
    from armopt.report import describe_plan

    assert plan.search.to_dict()["default_starts"] == len(default) and horizontal_global.search.to_dict()["default_starts"] is None
    assert f"{k} starts ran (the default's {len(default)}, then {k - len(default)} more)" in describe_plan(plan)


def test_k_of_the_count_the_default_ran_is_the_default_schedule_not_a_cut_of_it(horizontal, horizontal_global):
    """The count a default search reports (163 on problems/horizontal.yaml: its
    local solve's guess is one of the structured starts) is the threshold at
    which a K keeps the default's schedule: --starts 163 runs those 163 starts,
    and 162 cuts the schedule (fewer hops, the K's own order)."""
    structured, late = searchspace.structured_and_late(horizontal)
    direct = searchspace.candidate_guesses(horizontal, 1)[0]
    ran = horizontal_global.search.starts_run
    assert search.default_most(structured, late, direct=direct) == ran == search.default_most(structured, late) - 1
    default = [g.label for g, _ in horizontal_global.search.outcomes]
    same = solve(horizontal, starts=ran, seed=horizontal_global.search.seed)
    assert same.search.core_starts == ran and [g.label for g, _ in same.search.outcomes] == default
    assert abs(same.cost - horizontal_global.cost) <= 1e-9 * horizontal_global.cost
    from armopt.report import describe_plan

    assert f"{ran} starts ran (the default's schedule)" in describe_plan(same)
    cut = solve(horizontal, starts=ran - 1, seed=horizontal_global.search.seed)
    assert cut.search.core_starts is None and cut.search.starts_run == ran - 1


def test_the_default_schedules_hop_rounds_are_not_exact_with_the_ipopt_rescue_too(horizontal, monkeypatch):
    """The default's rounds take at most so many hops a parent (exact=False) and the
    rounds past it, under a K beyond the default's, exactly their count; also where
    fatrop's screen has its IPOPT rescue (a local name of the rescue once shadowed
    the schedule's K and made the default's rounds exact)."""
    calls = []
    real = search.hop_guesses

    def spy(*args, exact=True, round_no=1, **kwargs):
        calls.append((round_no, exact))
        return real(*args, exact=exact, round_no=round_no, **kwargs)

    monkeypatch.setattr(search, "hop_guesses", spy)
    d = searchspace.DEFAULTS
    plan = solve(horizontal, seed=1)
    assert plan.search.coarse_intervals and search.screen_solver(horizontal) == "fatrop"  # screened with the rescue
    assert calls == [(r, False) for r in range(1, 2 + d.rehop_rounds)]
    calls.clear()
    structured, late = searchspace.structured_and_late(horizontal)
    solve(horizontal, seed=1, starts=search.default_most(structured, late) + 8)
    assert calls == [(r, False) for r in range(1, 2 + d.rehop_rounds)] + [(2 + d.rehop_rounds, True)]


def test_k_starts_on_a_free_window_run_exactly_k_and_the_late_ones_after_the_first_hops():
    """With --starts K on a free window, K starts run, the late ones among them
    moved to the first round's hops (as by default), none twice."""
    import time

    from armopt.localsolve import LocalSolve, choose_solver, coarse_structure, structure_of

    import yaml

    from armopt.problem import parse_problem

    data = yaml.safe_load((ROOT / "bench" / "global" / "free_duration_example.yaml").read_text())
    problem = parse_problem({**data, "limits": {"elbow": [0.05, 3.1]}}, source="<test>")  # whole-arm turns only: few starts
    structured, late = searchspace.structured_guesses(problem), searchspace.late_guesses(problem)
    assert late
    k = next(k for k in range(8, 1000) if k - search.hop_count(k) >= len(structured) + len(late) + 2)  # some random ones too
    fine = structure_of(problem, choose_solver(problem, None, starts=1), searching=True)
    coarse = LocalSolve(problem, coarse_structure(problem, fine), hold_first=False, bounded=True)
    ran, exhausted, core = search._screen(problem, coarse, k, 2, time.monotonic() + 120, 0, searchspace.DEFAULTS)
    labels = [g.label for g, _ in ran]
    assert len(ran) == k and not exhausted and len(set(labels)) == k
    assert core is None  # K below the default's count: K replaces its schedule
    where = [labels.index(g.label) for g in late]
    first_round = [i for i, name in enumerate(labels) if " hop " in name and " of round " not in name]
    later = [i for i, name in enumerate(labels) if " of round " in name]
    assert first_round and later and max(first_round) < min(where) and max(where) < min(later)
    assert any(" random " in f" {name} " for name in labels)


def test_each_later_round_hops_from_the_best_optima_of_all_screened_before_it(horizontal_global):
    """Rounds 2, 3, ... perturb the cheapest distinct coarse optima of the screen
    and of every round before them together: each of their parents is one of those."""
    d = searchspace.DEFAULTS
    outcomes = horizontal_global.search.outcomes
    assert d.rehop_rounds >= 1
    for round_no in range(2, 2 + d.rehop_rounds):
        tag = f"of round {round_no}"
        hops = [i for i, (g, _) in enumerate(outcomes) if tag in g.label]
        assert 0 < len(hops) <= d.rehop_from * d.rehops
        assert hops == list(range(hops[0], hops[-1] + 1))  # one round at a time
        before = outcomes[: hops[0]]
        assert not any(f"of round {later}" in g.label for g, _ in before for later in range(round_no, 2 + d.rehop_rounds))
        assert any(" hop " in g.label and (round_no == 2 or f"of round {round_no - 1}" in g.label) for g, _ in before)  # the round before it ran
        converged = [(g, o) for g, o in before if o.status in ("optimal", "acceptable") and math.isfinite(o.f)]
        best = search._distinct(converged, key_cost=lambda go: go[1].f, key_class=lambda go: go[0].turns, rel=1e-4)
        if d.class_round and round_no == 1 + d.rehop_rounds:  # the last: the best of each of the cheapest classes
            best = [go for i, go in enumerate(best) if all(go[0].turns != other[0].turns for other in best[:i])]
        best = best[: d.rehop_from]
        for i in hops:
            guess = outcomes[i][0]
            rank = int(guess.label.rsplit("coarse optimum ", 1)[1])
            assert rank < d.rehop_from
            assert guess.turns == best[rank][0].turns  # the hop stays in its parent's class
            assert guess.base is not None


def test_hops_are_a_quarter_of_k_starts_shared_as_the_rounds_are():
    d = searchspace.DEFAULTS
    full = search.hop_rounds(None)
    assert full == (d.hop_from * d.hops,) + (d.rehop_from * d.rehops,) * d.rehop_rounds == (60, 24, 24)
    assert search.hop_count(None) == 108
    # a quarter of K: each later round its share rounded down, the first the rest
    assert search.hop_rounds(7) == (0, 0, 0) and search.hop_rounds(16) == (4, 0, 0)
    assert search.hop_rounds(20) == (3, 1, 1) and search.hop_rounds(40) == (6, 2, 2)
    assert search.hop_rounds(400) == (56, 22, 22) and search.hop_rounds(10_000) == full
    # ... but never more than a round's full count (107 hops: 61 + 23 + 23 by shares alone)
    assert search.hop_rounds(428) == (60, 24, 23)
    for k in range(0, 500):
        rounds = search.hop_rounds(k)
        assert sum(rounds) == search.hop_count(k) == (0 if k < 8 else min(k // 4, 108))
        assert all(0 <= r <= n for r, n in zip(rounds, full))


class _Coarse:
    """A stand-in for the screen's LocalSolve: each outcome's trajectory is a
    marker that names it."""

    def trajectory_of(self, outcome, guess):
        return type("Base", (), {"duration": 1.0, "name": outcome.name})()


def _screened(costs_by_class):
    from types import SimpleNamespace

    return [(searchspace.Guess(f"start {i}", 1.0, winding), SimpleNamespace(status="optimal", f=cost, name=f"o{i}"))
            for i, (winding, cost) in enumerate(costs_by_class)]


def test_a_hop_round_perturbs_the_cheapest_distinct_optima_at_most_so_many_a_parent(horizontal):
    from types import SimpleNamespace

    d = searchspace.DEFAULTS
    ran = _screened([((0, 0), 5.0), ((1, 1), 3.0), ((0, 0), 5.0 + 1e-9), ((0, 1), 4.0), ((1, 0), 9.0), ((-1, -1), 1.0)])
    second = search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, exact=False, round_no=2)
    assert len(second) == d.rehop_from * d.rehops  # capped at rehops a parent
    parents = {g.base.name for g in second}
    assert parents == {"o5", "o1", "o3"}  # the three cheapest distinct: 1.0, 3.0, 4.0
    first = search.hop_guesses(horizontal, _Coarse(), ran, 7, len(second), exact=False)
    assert [g.bump for g in first] != [g.bump for g in second]  # the rounds draw random numbers of their own
    assert all("of round 2" in g.label for g in second) and not any("of round 2" in g.label for g in first)
    third = search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, exact=False, round_no=3)
    assert [g.bump for g in third] != [g.bump for g in second] and all("of round 3" in g.label for g in third)
    # A second optimum of the cheapest class: round 2 takes it, the last round
    # (one parent a class) the next class's best instead.
    ran.append((searchspace.Guess("start 6", 1.0, (-1, -1)), SimpleNamespace(status="optimal", f=1.5, name="o6")))
    assert {g.base.name for g in search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, exact=False, round_no=2)} == {"o5", "o6", "o1"}
    last = 1 + d.rehop_rounds
    assert d.class_round and last == 3
    assert {g.base.name for g in search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, exact=False, round_no=last)} == {"o5", "o1", "o3"}
    # With one round around the incumbents it stays theirs (ca4a542's search).
    one = dataclasses.replace(d, rehop_rounds=1)
    assert search.hop_rounds(None, one) == (60, 24)
    assert {g.base.name for g in search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, one, exact=False, round_no=2)} == {"o5", "o6", "o1"}
    again = search.hop_guesses(horizontal, _Coarse(), ran, 7, 100, exact=False, round_no=2)
    assert [(g.bump, g.wave, g.duration) for g in again] == [(g.bump, g.wave, g.duration) for g in second]


def test_a_hop_round_without_a_converged_optimum_runs_random_starts_only_when_k_starts_must_run(horizontal):
    from types import SimpleNamespace

    failed = [(searchspace.Guess("start", 1.0, (0, 0)), SimpleNamespace(status="error", f=float("nan")))]
    assert search.hop_guesses(horizontal, _Coarse(), failed, 3, 24, exact=False, round_no=2) == []
    exact = search.hop_guesses(horizontal, _Coarse(), failed, 3, 24, exact=True, round_no=2)
    assert len(exact) == 24 and all(", random " in g.label and g.label.endswith(" of round 2") for g in exact)
    first = search.hop_guesses(horizontal, _Coarse(), failed, 3, 24, exact=True)
    assert {g.label for g in first}.isdisjoint(g.label for g in exact)
    # ... and from the random starts of a K above 10000 (they once counted on from 10000 a round)
    many = searchspace.random_guesses(horizontal, 10_030, 3)
    assert {g.label for g in first + exact}.isdisjoint(g.label for g in many)
    third = search.hop_guesses(horizontal, _Coarse(), failed, 3, 24, exact=True, round_no=3)
    assert len(third) == 24 and {g.label for g in third}.isdisjoint(g.label for g in first + exact)
    assert [g.bump for g in third] != [g.bump for g in exact]  # a stream of its own


def test_random_starts_draw_their_classes_as_numpys_weighted_choice(horizontal):
    """random_guesses draws each class by one uniform and the cumulative weights
    (faster); the starts, and so the plans, are those of rng.choice(p=weights)."""
    classes = searchspace.screened_classes(horizontal)
    weights = np.array([1.0 / (1 + i) for i in range(len(classes))])
    weights /= weights.sum()
    for seed in (0, 7):
        rng = np.random.default_rng(seed)
        expected = []
        for _ in range(300):
            expected.append(tuple(classes[int(rng.choice(len(classes), p=weights))]))
            rng.normal(0.0, 1.0, 2), rng.normal(0.0, 1.0, 2)  # the bump and the wave (a fixed duration draws none)
        assert [g.turns for g in searchspace.random_guesses(horizontal, 300, seed)] == expected
    assert len(set(expected)) > 3


def test_winding_classes_are_per_joint():
    problem = make_problem(search={"mode": "global"})
    classes = searchspace.winding_classes(problem)
    assert (0, 0) == classes[0]
    assert any(a != b for a, b in classes)  # the elbow can make a net turn
    assert (-1, -2) in classes  # two turns of q2: the basic reach's cheapest class
    # Within two turns per joint, only those within two extra turns of total rotation.
    start = problem.start.state[:2]
    rotation = [float(np.abs(searchspace.goal_state(problem, c)[:2] - start).sum()) for c in classes]
    assert rotation == sorted(rotation) and rotation[-1] <= rotation[0] + 4 * math.pi + 1e-9
    every = [(a, b) for a in range(-2, 3) for b in range(-2, 3)]
    left_out = [c for c in every if c not in classes]
    assert left_out and all(float(np.abs(searchspace.goal_state(problem, c)[:2] - start).sum()) > rotation[0] + 4 * math.pi for c in left_out)


def test_guess_shapes_keep_the_end_states():
    problem = make_problem()
    for shape in searchspace.SHAPES:
        guess = searchspace._shaped(problem, 1.3, (0, -1), shape, 2.0)
        q, qd, qdd = searchspace.guess_motion(problem, guess, np.array([0.0, 1.3]))
        np.testing.assert_allclose(q[0], problem.start.q, atol=1e-12)
        np.testing.assert_allclose(q[1], searchspace.goal_state(problem, (0, -1))[:2], atol=1e-12)
        np.testing.assert_allclose(qd, 0.0, atol=1e-12)
        np.testing.assert_allclose(qdd, 0.0, atol=1e-9)
        # ... and the accelerations are the rates' derivative (central differences).
        t = np.linspace(0.1, 1.2, 7)
        h = 1e-6
        _, qd_p, _ = searchspace.guess_motion(problem, guess, t + h)
        _, qd_m, _ = searchspace.guess_motion(problem, guess, t - h)
        _, _, qdd_t = searchspace.guess_motion(problem, guess, t)
        np.testing.assert_allclose((qd_p - qd_m) / (2 * h), qdd_t, rtol=1e-6, atol=1e-5)


def test_the_cli_reports_the_search_and_draws_the_alternatives(tmp_path):
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "armopt", "solve", str(HORIZONTAL), "--out", str(out), "--starts", "12", "--seed", "2"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stderr
    assert "global search: 12 starts ran" in run.stdout
    summary = json.loads((out / "horizontal" / "summary.json").read_text())
    assert summary["search"]["starts"] == 12 and summary["search"]["seed"] == 2
    optima = summary["search"]["optima"]
    assert optima and all({"class", "duration", "cost", "start"} <= set(o) for o in optima)
    assert math.isclose(optima[0]["cost"], summary["cost"], rel_tol=1e-12)
    assert (out / "horizontal" / "alternatives.png").stat().st_size > 10_000
    local = subprocess.run(
        [sys.executable, "-m", "armopt", "solve", str(HORIZONTAL), "--out", str(out), "--local", "--no-figures"],
        capture_output=True, text=True, timeout=600,
    )
    assert local.returncode == 0, local.stderr
    assert json.loads((out / "horizontal" / "summary.json").read_text())["search"]["mode"] == "local"


def test_the_global_bench_reaches_the_stored_brute_force_best(tmp_path, monkeypatch):
    from armopt import globalbench
    from armopt.globalbench import run_global

    stored = json.loads((ROOT / "bench" / "global" / "reference.json").read_text())
    names = ["single_class_reach", "horizontal_classes", "serial_reach_fixed"]
    for name in names:
        (tmp_path / f"{name}.yaml").write_text((ROOT / "bench" / "global" / f"{name}.yaml").read_text())
    problems = {n: dict(stored["problems"][n]) for n in names}
    # A best known 1% below anything found: every search misses it, and still reaches the brute-force best.
    problems["serial_reach_fixed"]["best_known_cost"] = 0.99 * problems["serial_reach_fixed"]["best_cost"]
    (tmp_path / "reference.json").write_text(json.dumps({"problems": problems}))
    calibrations = iter([0.010, 0.012])  # the careful script's solve before and after [s]
    monkeypatch.setattr(globalbench, "bare_solve_s", lambda: next(calibrations))
    table, rows = run_global(tmp_path, tmp_path / "out", progress=None, seeds=(0, 3))
    assert sorted(r["name"] for r in rows) == sorted(names)
    missed = [r for r in rows if r["name"] == "serial_reach_fixed"]
    rows = [r for r in rows if r["name"] != "serial_reach_fixed"]
    assert not missed[0]["hit"] and not any(run["hit"] for run in missed[0]["runs"])
    assert all(run["brute_force_hit"] for run in missed[0]["runs"])
    for r in rows:
        assert r["hit"], r  # within 1e-3 of 300 random starts' best, or better
        assert r["cost"] <= r["local_cost"] * (1 + 1e-9)
        assert [run["seed"] for run in r["runs"]] == [0, 3]  # each seed searched once, the row is the first's
        assert r["runs"][0]["cost"] == r["cost"]
    assert "Over seeds 0, 3: 4 of 6 searches reached it" in table
    # The brute-force best alone, and each search's wall time in the careful bare script's solves (their mean, 11 ms).
    assert "Against the brute-force best alone (reference.json's best_cost, the issue's reference): 6 of 6 searches" in table
    for r in rows + missed:
        assert r["brute_force"] == stored["problems"][r["name"]]["best_cost"]
        assert r["bare_solves"] == pytest.approx(r["wall_s"] / 0.011)
        for run in r["runs"]:
            assert run["bare_solves"] == pytest.approx(run["wall_s"] / 0.011) and run["ratio"] > 0
    assert "in 10.0 ms before the run and 12.0 ms after" in table
    lines = table.splitlines()
    assert lines[1].count("---") == lines[0].count(" |") == 12
    by_name = {r["name"]: r for r in rows}
    assert by_name["single_class_reach"]["starts"] == 1  # nothing to search
    assert by_name["horizontal_classes"]["cost"] < 0.8 * by_name["horizontal_classes"]["local_cost"]
    assert "on 2 of 3" in table and (tmp_path / "out" / "global_bench.md").exists()
    # Without seeds, each problem runs once at its own search.seed, and the table has no seed column.
    single = tmp_path / "single_class_reach.yaml"
    single.write_text(single.read_text() + "search: {seed: 5}\n")
    table, rows = run_global(tmp_path, None, names=["single_class_reach"], progress=None, calibrate=False)
    assert [run["seed"] for run in rows[0]["runs"]] == [5]
    assert "other seeds" not in table and "Over seeds" not in table


def test_the_global_bench_says_when_its_local_solve_failed():
    from armopt.globalbench import _table

    row = {"name": "p", "best": 1.0, "cost": 1.0, "gap": 0.0, "hit": True, "local_cost": 2.5, "starts": 3, "converged": 3,
           "distinct": 1, "wall_s": 1.0, "ratio": 2.0}
    assert "| 2.5000 (inaccurate) |" in _table([dict(row, local_status="inaccurate", local_success=False)])
    assert "| 2.5000 |" in _table([dict(row, local_status="optimal", local_success=True)])


def test_the_global_bench_table_of_one_seed_reads_as_before_and_of_several_counts_every_miss():
    from armopt.globalbench import _table

    row = {"name": "p", "best": 1.0, "cost": 1.0, "gap": 0.0, "hit": True, "local_cost": 2.5, "starts": 3, "converged": 3,
           "distinct": 1, "wall_s": 1.0, "ratio": 2.0, "local_success": True}
    one = _table([dict(row, runs=[{"seed": 0, "cost": 1.0, "gap": 0.0, "hit": True, "wall_s": 1.0}])])
    assert one.splitlines()[0].endswith("| x one local solve |") and "other seeds" not in one and "Over seeds" not in one
    runs = [{"seed": 0, "cost": 1.0, "gap": 0.0, "hit": True, "wall_s": 1.0},
            {"seed": 1, "cost": 1.2, "gap": 0.2, "hit": False, "wall_s": 3.5},
            {"seed": 2, "cost": 1.0, "gap": 0.0, "hit": True, "wall_s": 2.0}]
    several = _table([dict(row, runs=runs), dict(row, name="q", runs=[dict(r, hit=True, gap=0.0, cost=1.0) for r in runs])])
    assert "| 1: 1.2000 (miss) in 3.50 s, 2: 1.0000 in 2.00 s |" in several
    assert "Over seeds 0, 1, 2: 5 of 6 searches reached it (2 at seed 0, 1 at seed 1, 2 at seed 2)" in several
    assert "2 over 3 s." in several


def test_the_global_bench_counts_the_searches_within_the_issues_bounds_in_bare_script_solves():
    """The issue's 3 s on a machine where the careful script solves in 7 ms are
    429 of its solves; here it solved in 10 and 12 ms, so 4.71 s: of searches
    of 1, 4.5 and 5 s (91, 409 and 455 solves) two are within, and of their
    ratios to one local solve (10, 30 and 31) two are within 30."""
    from armopt.globalbench import BOUND_BARE, _table

    assert round(BOUND_BARE) == 429
    unit = 0.011
    row = {"name": "p", "best": 1.0, "cost": 1.0, "gap": 0.0, "hit": True, "local_cost": 2.5, "starts": 3, "converged": 3,
           "distinct": 1, "wall_s": 1.0, "ratio": 10.0, "local_success": True, "bare_solves": 1.0 / unit}
    runs = [{"seed": s, "cost": c, "gap": c - 1.0, "hit": c <= 1.0, "brute_force_hit": c <= 1.1, "wall_s": w, "ratio": q, "bare_solves": w / unit}
            for s, c, w, q in ((0, 1.0, 1.0, 10.0), (1, 1.05, 4.5, 30.0), (2, 1.2, 5.0, 31.0))]
    table = _table([dict(row, runs=runs)], {"before_s": 0.010, "after_s": 0.012, "unit_s": unit})
    assert table.splitlines()[0].endswith("| wall [s] | wall [bare solves] | x one local solve | other seeds |")
    assert "| 1.00 | 91 | 10.0 |" in table
    lines = table.splitlines()
    assert lines[1].count("---") == lines[0].count(" |") == 12
    assert "Against the brute-force best alone (reference.json's best_cost, the issue's reference): 2 of 3 searches" in table
    assert "Within 30 times one local solve: 2 of the 3 searches whose local solve succeeded." in table
    assert "in 10.0 ms before the run and 12.0 ms after (7 ms on the brief's machine); a bare solve is their mean." in table
    assert "are 428.6 of its solves, 4.71 s here: 2 of 3 searches within that; median 409 solves, max 455." in table
    # A ratio to a local solve that failed is counted apart; an even count's median is the mean of the middle two.
    # (one local solve a problem: here q's failed, and its one search is counted apart)
    ok = [run for run in runs if run["seed"] != 2] + [dict(runs[0], seed=3, wall_s=2.0, bare_solves=2.0 / unit)]
    failed = [dict(row, runs=ok), dict(row, name="q", local_success=False, local_status="inaccurate", runs=[runs[2]])]
    table = _table(failed, {"before_s": 0.010, "after_s": 0.012, "unit_s": unit})
    assert "Within 30 times one local solve: 3 of the 3 searches whose local solve succeeded (1 more against a local solve that failed)." in table
    # The row's own ratio to a failed local solve is left out of the rows' median too.
    rows = [dict(row, name="a", ratio=10.0), dict(row, name="b", ratio=1.5, local_success=False, local_status="inaccurate"), dict(row, name="c", ratio=20.0)]
    assert "x one local solve median 15.0, max 20.0 (of the 2 whose local solve succeeded)." in _table(rows)
    assert "median 295 solves" in table  # (182 + 409) / 2, not the upper 409


def test_the_global_bench_gap_is_relative_and_misses_what_is_not_finite():
    from armopt.globalbench import HIT, _gap

    assert _gap(1.001, 1.0) <= HIT and _gap(1.0011, 1.0) > HIT and _gap(0.5, 1.0) < 0
    assert _gap(-0.999, -1.0) == pytest.approx(1e-3) and _gap(1e-13, 0.0) == pytest.approx(0.1)
    assert _gap(math.inf, 1.0) == math.inf and _gap(math.nan, 1.0) == math.inf


def test_the_searchs_workers_die_with_a_killed_solve(tmp_path):
    import time

    pytest.importorskip("psutil")
    script = tmp_path / "solve.py"
    script.write_text(
        "import armopt\n"
        f"p = armopt.load_problem({str(ROOT / 'bench' / 'global' / 'swingup_serial_free.yaml')!r})\n"
        "armopt.solve(p, workers=2, starts=400)\n"
    )
    process = subprocess.Popen([sys.executable, str(script)], start_new_session=True)
    deadline = time.monotonic() + 120
    workers = []
    while time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.2)
        workers = children(process.pid)
    alive = kill_and_find_orphans(process, workers)  # the main process only
    assert len(workers) >= 2, "the search's workers did not start"
    assert not alive, f"orphaned workers: {[w.pid for w in alive]}"


def test_a_second_refinement_reuses_the_screen(horizontal):
    # The planner's fallback from fatrop to IPOPT refines the same coarse optima.
    from armopt import localsolve

    fine = localsolve.LocalSolve(horizontal, localsolve.structure_of(horizontal, "ipopt"))
    coarse = localsolve.LocalSolve(horizontal, localsolve.coarse_structure(horizontal, fine.structure), hold_first=False)
    first = search.global_search(horizontal, coarse, fine, 30, seed=1)
    screened_time = coarse.solve_time_s
    again = search.global_search(horizontal, coarse, fine, 30, seed=1, screened=first)
    assert coarse.solve_time_s == screened_time  # no coarse start ran again
    assert again.starts_run == first.starts_run == 30
    assert [o.cost for o in again.optima] == pytest.approx([o.cost for o in first.optima], rel=1e-9)


def test_optima_are_ranked_after_refinement_when_the_mesh_was_too_coarse():
    """A 5.8 s serial swing-up under weak motors: on the problem's 60 intervals
    the cheapest optimum is not the cheapest once each is refined to the
    tolerance. The planner refines the rivals too and returns the cheapest
    accurate plan (planner._refined_best)."""
    problem = armopt.load_problem(ROOT / "bench" / "global" / "swingup_serial_free.yaml")
    plan = solve(problem)
    assert plan.success and plan.audit.accurate, plan.message
    refined = plan.search.refined
    assert len(refined) >= 2  # the best on the mesh moved in its refinement, so rivals were refined
    accurate = [r for r in refined if r["status"] in ("optimal", "acceptable")]
    assert plan.cost <= min(r["cost"] for r in accurate) * (1 + 1e-9)
    # The premise: refinement moved the mesh's best by more than RIVALS_MOVED.
    first = refined[0]
    assert abs(first["cost"] - first["cost_on_mesh"]) > 1e-3 * abs(first["cost_on_mesh"])
    assert json.loads(json.dumps(plan.search.to_dict()))["refined"] == refined


def test_the_obstacle_guesses_are_the_smallest_clear_bumps_on_each_side():
    """The batched candidates agree with each candidate's path checked alone."""
    import math

    from armopt import geometry
    from armopt.problem import load_problem

    problem = load_problem(ROOT / "bench" / "global" / "two_obstacles_fixed.yaml")
    k0 = searchspace.base_winding(problem)
    guesses = searchspace._obstacle_guesses(problem, 1.5, k0)
    margin = 0.05 * sum(problem.arm.lengths)  # collision: end-effector
    assert len(guesses) >= 2
    directions = [np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    candidates = [(0.0, 0.0)] + [tuple(m * d) for m in np.linspace(0.2, 3.0, 15) for d in directions]
    for g in guesses:
        i, side = int(g.label.split()[1]), g.label.split()[2]
        path = searchspace._joint_path(problem, g)
        assert geometry.clearance(problem, path).min() >= margin
        sign = 1.0 if side == "left" else -1.0
        assert np.sign(searchspace._side(problem.arm.fk_many(path), problem.obstacles[i].center)) == sign
        for bump in candidates:  # no smaller bump clears on that side
            if np.hypot(*bump) < np.hypot(*g.bump) - 1e-12:
                other = searchspace._joint_path(problem, searchspace.Guess("c", 1.5, k0, bump))
                passes = np.sign(searchspace._side(problem.arm.fk_many(other), problem.obstacles[i].center)) == sign
                assert not (geometry.clearance(problem, other).min() >= margin and passes)


def test_the_screens_fatrop_starts_are_bounded_even_in_a_batch_worker(monkeypatch):
    """A batch worker is killed at the batch's limit, so fatrop solves right
    there (workers.BOUND_S); the screen's fatrop starts still run in a worker
    stopped at their own limit (fatrop spun on a goal of the goal map until
    the batch's 300 s)."""
    from dataclasses import replace

    from armopt import localsolve, workers

    monkeypatch.setattr(workers, "BOUND_S", 300.0)
    problem = make_problem(search={"mode": "global"})
    fine = localsolve.structure_of(problem, "ipopt")
    coarse = replace(localsolve.coarse_structure(problem, fine), solver="fatrop",
                     options=(("max_iter", 60), ("max_wall_time", 1e-4), ("tol", 1e-4)))
    bounded = localsolve.LocalSolve(problem, coarse, hold_first=False, bounded=True)
    guesses = searchspace.global_starts(problem, 3, 0)
    outcomes = bounded.solve_guesses(guesses, workers=1)
    assert [o.status for o in outcomes] == ["time-limit"] * 3  # each stopped at 0.1 ms
    free = localsolve.LocalSolve(problem, coarse, hold_first=False)  # not bounded: it runs to the end here
    assert free.solve_guesses(guesses[:1], workers=1)[0].status in ("optimal", "acceptable", "max-iterations")


def test_the_terminal_report_says_refined_only_of_a_refined_plan_and_names_moved_points():
    import dataclasses

    from armopt.report import describe_plan

    plan = solve(make_problem(duration={"free": True, "min": 0.6, "max": 2.0, "guess": 1.0}, cost={"effort": 1.0, "time": 5.0},
                              transcription={"intervals": 12, "refine": False}), mode="local")
    assert len(plan.starts) > 1
    text = describe_plan(plan)
    assert "after its mesh refinement" not in text and "mesh refined" not in text
    meshes = [{"intervals": 12}, {"intervals": 12}, {"intervals": 15}]
    refined = dataclasses.replace(plan, refinement={"meshes": meshes, "time_s": 0.1})
    text = describe_plan(refined)
    assert "mesh refined: 12 -> 12 (points moved) -> 15 intervals" in text
    assert "costs on the 12-interval mesh; the plan's above: after its mesh refinement" in text


def test_the_screen_runs_no_start_twice():
    # An obstacle's side that the straight guess already passes on has no bump: that start was run twice.
    from armopt.problem import load_problem

    for name in ("obstacle_mars_free", "two_obstacles_fixed"):
        problem = load_problem(ROOT / "bench" / "global" / f"{name}.yaml")
        starts = searchspace.global_starts(problem, None, 0) + searchspace.late_guesses(problem)
        assert bool(searchspace.late_guesses(problem)) == problem.duration.free
        motions = {(g.duration, tuple(g.turns), tuple(g.bump), tuple(g.wave)) for g in starts}
        assert len(motions) == len(starts)
        if name == "two_obstacles_fixed":
            assert any("obstacle" in g.label for g in starts)  # the sides with a bump are still there


# ---------------------------------------------------------------------- mirror symmetry
HALF_PI = math.pi / 2
SWING_UP = dict(start={"q": [-HALF_PI, -HALF_PI]}, goal={"q": [HALF_PI, HALF_PI]}, duration=3.0,
                limits={"torque": [12.0, 6.0]}, transcription={"intervals": 30}, search={"mode": "global"})


def swing_up(**changes):
    """A swing-up from hanging to upright under weak motors, its keys replaced by ``changes``."""
    from armopt.bench import BASIC
    from armopt.problem import parse_problem

    return parse_problem({**BASIC, **SWING_UP, **changes}, source="<test>", default_name="swing_up")


def test_mirror_symmetry_is_recognised_only_where_the_reflection_maps_the_problem_onto_itself():
    problem = swing_up()
    # hanging -> upright: class w's mirror image ends at 2 q_start - q_goal - 2 pi w = q_goal + 2 pi ((-1, -1) - w)
    assert searchspace.mirror(problem) == (-1, -1)
    assert searchspace.mirror(swing_up(**{"goal": {"q": [-HALF_PI, HALF_PI]}})) == (0, -1)  # folded upwards
    assert searchspace.mirror(swing_up(**{"limits": {"torque": [12.0, 6.0], "elbow": [-1.0, 1.0]}})) == (-1, -1)
    # Without gravity any line through the shoulder is a mirror; under gravity only the vertical.
    arm = {"lengths": [1.0, 1.0], "masses": [1.0, 1.0]}
    flat = {"start": {"q": [0.0, 0.0]}, "goal": {"q": [math.pi, math.pi]}, "arm": {**arm, "gravity": 0.0}}
    assert searchspace.mirror(swing_up(**flat)) == (-1, -1)
    assert searchspace.mirror(swing_up(**{**flat, "arm": {**arm, "gravity": 9.81}})) is None
    not_symmetric = {
        "a reach between points": dict(start={"xy": [1.2, -0.6]}, goal={"xy": [-0.4, 1.3]}),
        "a goal off the line": dict(goal={"q": [HALF_PI, 1.0]}),
        "links of the start on two lines": dict(start={"q": [-HALF_PI, 0.0]}, goal={"q": [HALF_PI, 0.0]}),
        "a moving start": dict(start={"q": [-HALF_PI, -HALF_PI], "velocity": [0.5, 0.0]}),
        "an elbow range with a side": dict(limits={"torque": [12.0, 6.0], "elbow": [-0.5, 1.0]}),
        "joint ranges with a side": dict(limits={"torque": [12.0, 6.0], "angles": [[-3.0, 8.0], [-3.0, 8.0]]}),
        "an obstacle": dict(obstacles=[{"center": [1.2, 1.0], "radius": 0.1}]),
        "a moving goal": dict(goal={"q": [HALF_PI, HALF_PI], "velocity": [0.0, 0.3]}),
        "a via point": dict(via=[{"xy": [0.5, 0.5]}]),
    }
    for what, changes in not_symmetric.items():
        assert searchspace.mirror(swing_up(**changes)) is None, what


@pytest.mark.parametrize("changes", [
    {},
    # motors at the joints, a load at the tip, a free duration with a time price, a goal held against gravity
    dict(arm={"lengths": [1.0, 0.8], "masses": [1.2, 0.7], "gravity": 9.81, "actuation": "relative", "payload": {"mass": 0.3, "inertia": 0.01}},
         duration={"free": True, "min": 1.5, "max": 5.0, "guess": 3.0}, cost={"effort": 1.0, "time": 2.0},
         goal={"q": [HALF_PI, HALF_PI], "hold": True}),
], ids=["absolute", "relative-payload-free-hold"])
def test_the_mirror_image_of_an_optimum_is_an_optimum_of_its_mirror_class_at_the_same_cost(changes):
    """Two independent local solves, one from a guess and one from its mirror
    image: the reflection q -> 2 q_start - q, tau -> -tau maps one optimum onto
    the other, which is what lets the search screen one class of each pair."""
    problem = swing_up(**changes)
    m = searchspace.mirror(problem)
    assert m == (-1, -1)
    guess = searchspace._shaped(problem, 3.0, (0, 1), "back-swing", 2.0)
    twin = searchspace.Guess("mirror image", 3.0, (m[0] - 0, m[1] - 1), tuple(-v for v in guess.bump), tuple(-v for v in guess.wave))
    a, b = solve(problem, guess=guess), solve(problem, guess=twin)
    assert a.converged and b.converged
    assert a.winding == (0, 1) and b.winding == (-1, -2)
    assert b.cost == pytest.approx(a.cost, rel=1e-7)
    assert b.duration == pytest.approx(a.duration, rel=1e-7)
    t = np.linspace(0.0, float(a.duration), 41)
    q_start = np.array(problem.start.q)
    np.testing.assert_allclose(b.trajectory.state(t)[:, :2], 2 * q_start - a.trajectory.state(t)[:, :2], atol=1e-5)
    np.testing.assert_allclose(b.trajectory.torque(t), -a.trajectory.torque(t), atol=1e-4 * np.abs(a.tau).max())


def test_a_mirror_symmetric_search_screens_one_class_of_each_pair_and_names_the_other(tmp_path):
    problem = swing_up()
    m, k0 = searchspace.mirror(problem), searchspace.base_winding(problem)
    every = searchspace.winding_classes(problem)
    screened = searchspace.screened_classes(problem)
    twin = lambda c: (m[0] - c[0], m[1] - c[1])  # noqa: E731
    assert k0 in screened  # the local solve's class
    assert all(c in screened or twin(c) in screened for c in every)  # every class, or its mirror image
    assert not any(twin(c) != c and twin(c) in screened for c in screened)  # never both of a pair
    assert len(screened) < len(every)
    assert searchspace.screened_classes(problem, replace_defaults(mirror=False)) == every
    plan = solve(problem, starts=24, seed=2)
    report = plan.search
    assert report.mirrored and {g.turns for g, _ in report.outcomes} <= set(screened)
    for o in report.optima:
        absolute = (o.winding[0] + k0[0], o.winding[1] + k0[1])
        assert (o.mirror_class[0] + k0[0], o.mirror_class[1] + k0[1]) == twin(absolute)
    assert report.to_dict()["mirrored"] and report.to_dict()["optima"][0]["mirror_class"] == list(report.optima[0].mirror_class)
    from armopt.report import describe_plan

    text = describe_plan(plan)
    assert "mirror-symmetric" in text and "(its mirror image: class" in text
    # Not symmetric: every class, no mirror named.
    reach = solve(make_problem(duration={"free": True, "min": 0.5, "max": 2.0, "guess": 1.0}), mode="global", starts=12, seed=2)
    assert not reach.search.mirrored and all(o.mirror_class is None for o in reach.search.optima)


def replace_defaults(**changes):
    from dataclasses import replace

    return replace(searchspace.DEFAULTS, **changes)


def test_the_mirrored_screen_covers_every_structured_start_or_its_mirror_image():
    """Each structured start of the unmirrored screen is screened, or its mirror
    image is: also where a shape's direction does not follow the reflection (the
    folded reach's shoulder, which ends where it started)."""
    from armopt.searchspace import Guess, structured_guesses

    for problem in (swing_up(), swing_up(goal={"q": [-HALF_PI, HALF_PI]})):
        m = searchspace.mirror(problem)
        full = structured_guesses(problem, replace_defaults(mirror=False))
        reduced = structured_guesses(problem)
        assert len(reduced) < len(full)

        def image(g):
            return Guess(g.label, g.duration, (m[0] - g.turns[0], m[1] - g.turns[1]), tuple(-v for v in g.bump), tuple(-v for v in g.wave))

        def screened(g):
            return any(searchspace._same_motion(g, r) for r in reduced)

        missing = [g.label for g in full if not screened(g) and not screened(image(g))]
        assert not missing, (problem.goal.q, missing)


def test_a_window_narrower_than_the_searchs_margins_is_searched_at_its_middle():
    """The search draws its durations 3% inside a free window; a window narrower
    than that (min 0.9999, max 1) made numpy's 'high - low < 0' an input error
    naming nothing. Now its starts take the window's middle, and it solves."""
    problem = make_problem(duration={"free": True, "min": 0.9999, "max": 1.0}, cost={"effort": 1.0, "time": 1.0},
                           transcription={"intervals": 12, "refine": False}, search={"mode": "global"})
    lo, hi = searchspace.inner_window(problem.duration)
    assert lo == hi == pytest.approx(math.sqrt(0.9999))
    assert searchspace.inner_window(make_problem(duration={"free": True, "min": 0.5, "max": 2.0}).duration) == (0.5 * 1.03, 2.0 * 0.97)
    plan = solve(problem, seed=0)
    # (the solver's bounds hold to its bound relaxation, IPOPT's 1e-8 relative)
    assert plan.converged and plan.search.mode == "global" and 0.9999 * (1 - 2e-8) <= plan.duration <= 1.0 * (1 + 2e-8)
    assert all(0.9999 <= g.duration <= 1.0 for g, _ in plan.search.outcomes)
