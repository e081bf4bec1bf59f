import os

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

# The same examples on every run: a property test that fails, fails again.
settings.register_profile("armopt", derandomize=True, deadline=None)
settings.load_profile("armopt")

import copy  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from armopt.problem import parse_problem  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "problems").glob("*.yaml"))

from armopt.bench import BASIC  # noqa: E402  (the basic reach, one definition for bench and tests)


def merge(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def make_problem(**changes):
    """The basic reach with some keys changed (nested dicts merge)."""
    return parse_problem(merge(BASIC, changes), source="<test>", default_name="basic")


@pytest.fixture
def basic():
    return make_problem()


def children(pid):
    """The processes below ``pid`` (psutil)."""
    import psutil

    return psutil.Process(pid).children(recursive=True)


def still_running(processes, timeout=20.0):
    """Those of ``processes`` still running after ``timeout`` (a zombie that
    nobody has reaped yet counts as ended)."""
    import time

    import psutil

    deadline = time.monotonic() + timeout
    while True:
        alive = []
        for p in processes:
            try:
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


def kill_and_find_orphans(process, workers):
    """Kill ``process`` alone (SIGKILL, not its group), then return those of its
    ``workers`` still running; the whole group is killed afterwards either way."""
    import os
    import signal

    try:
        process.kill()
        process.wait(timeout=30)
        return still_running(workers)
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
