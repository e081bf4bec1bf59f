"""Worker processes that never outlive the process that started them."""

from __future__ import annotations

import os
import signal
import sys


def die_with_parent(parent: int) -> None:
    """Have the kernel kill this worker if ``parent`` dies (Linux), so a killed
    batch or solve leaves no orphans solving on."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(0)


#: In a worker process that is killed at a wall-time limit (a :func:`fork_map`
#: worker given ``limit_s``, or a batch's worker), that limit [s]; else None.
#: :func:`armopt.run.run` reads it: fatrop, which has no wall-time limit of its
#: own, then solves right there instead of in a forked child of its own.
BOUND_S: float | None = None


def mark_bounded(limit_s: float) -> None:
    """Say that this process is killed if it runs past ``limit_s`` [s] on one item."""
    global BOUND_S
    BOUND_S = float(limit_s)


# The work of the current :func:`fork_map`, inherited by its forked workers
# (so that neither the function nor its items, which may hold built solvers,
# are ever pickled: only their indices go out, and the results come back).
_WORK: tuple | None = None


def _serve(jobs: int, results: int) -> None:
    """A worker's loop: read an item's index, send back its pickled result; stop at EOF."""
    fn, items = _WORK
    while True:
        index = _read_exactly(jobs, 4)
        if index is None:
            return
        try:
            reply = ("ok", fn(items[int.from_bytes(index, "little")]))
        except BaseException as error:  # noqa: BLE001 - said to the parent, which raises it
            reply = ("error", f"{type(error).__name__}: {error}")
        send(results, reply)


def send(fd: int, value) -> None:
    """Write ``value`` to ``fd``, pickled, behind its length (8 bytes)."""
    import pickle

    data = pickle.dumps(value)
    _write_all(fd, len(data).to_bytes(8, "little") + data)


def receive(fd: int):
    """Read one value that :func:`send` wrote to ``fd``, waiting for it whole.
    Raises EOFError if the pipe closes first."""
    import pickle

    size = _read_exactly(fd, 8)
    data = None if size is None else _read_exactly(fd, int.from_bytes(size, "little"))
    if data is None:
        raise EOFError
    return pickle.loads(data)


def unpack(buffer: bytes):
    """``(True, value)`` once ``buffer`` holds one whole :func:`send`, else ``(False, None)``."""
    import pickle

    size = int.from_bytes(buffer[:8], "little") if len(buffer) >= 8 else None
    if size is not None and len(buffer) - 8 >= size:
        return True, pickle.loads(buffer[8 : 8 + size])
    return False, None


class Reply:
    """One :func:`send` read from a pipe as it arrives, whatever the chunks."""

    def __init__(self):
        self.buffer = b""

    def read(self, fd: int):
        """Read what is there: ``(True, value)`` once whole, else ``(False, None)``.
        Raises EOFError if the writer closed the pipe (died) first."""
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            raise EOFError
        self.buffer += chunk
        return unpack(self.buffer)


def _read_exactly(fd: int, n: int) -> bytes | None:
    chunks, got = [], 0
    while got < n:
        chunk = os.read(fd, n - got)
        if not chunk:
            return None
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def start_server(serve, setup=None) -> tuple[int, int, int]:
    """Fork a process that runs ``serve(jobs, results)`` on two pipes and then
    exits (it dies with this process, and leaves Ctrl-C to it); ``setup()``
    runs in it first. Returns its pid, the job pipe's write end and the
    result pipe's read end (closing the job pipe ends a ``serve`` that reads to EOF)."""
    parent = os.getpid()
    job_read, jobs = os.pipe()
    results, result_write = os.pipe()
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            os.close(jobs)
            os.close(results)
            die_with_parent(parent)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
            if setup is not None:
                setup()
            serve(job_read, result_write)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(job_read)
    os.close(result_write)
    return pid, jobs, results


class _Worker:
    def __init__(self, limit_s: float | None = None):
        # the worker serves until the parent closes the job pipe
        setup = None if limit_s is None else (lambda: mark_bounded(limit_s))
        self.pid, self.jobs, self.results = start_server(_serve, setup)
        self.index, self.started, self.pending = None, 0.0, Reply()

    def give(self, index: int) -> None:
        import time

        self.index, self.started, self.pending = index, time.monotonic(), Reply()
        _write_all(self.jobs, index.to_bytes(4, "little"))

    def reply(self):
        """Read what is there; the (status, value) reply once whole, else None.
        Raises EOFError if the worker died."""
        whole, reply = self.pending.read(self.results)
        if whole:
            self.index = None
            return reply
        return None

    def stop(self, kill: bool = False) -> None:
        end_process(self.pid, (self.jobs, self.results), kill)


def end_process(pid: int, fds, kill: bool) -> None:
    """Close a worker's pipe ends ``fds`` (it ends at EOF), kill it first if
    ``kill``, and reap it."""
    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass
    if kill:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:
        pass


def fork_map(fn, items: list, workers: int, limit_s: float | None = None, timed_out=None, until=None, isolate: bool = False) -> list:
    """``[fn(item) for item in items]``, in up to ``workers`` forked processes
    where there are several of both (the results must pickle), else here.

    The workers inherit this process's memory (its built NLPs: nothing is
    pickled on the way out) and die with it. ``limit_s``: an item still running
    after that long [s] has its worker killed (and replaced), and its result is
    ``timed_out(item, limit_s)``: the bound on a solver that has none of its own
    (so is a worker's crash, as ``timed_out(item, None)``). ``until(index,
    result)``: once it is true the map stops, the items not finished are left
    ``None`` and their workers are stopped (work done on speculation).
    ``isolate``: in a worker even when there is one worker or one item, so that
    ``limit_s`` holds (a worker with a limit has :data:`BOUND_S` set). Here, in
    one process, ``fn`` must bound itself."""
    global _WORK
    import multiprocessing
    import select
    import time

    items = list(items)
    forking = "fork" in multiprocessing.get_all_start_methods()
    if not items or not forking or (not isolate and (workers <= 1 or len(items) <= 1)):
        done: list = [None] * len(items)
        for index, item in enumerate(items):
            done[index] = fn(item)
            if until is not None and until(index, done[index]):
                break
        return done
    _WORK = (fn, items)
    results: list = [None] * len(items)
    pending = list(range(len(items)))[::-1]
    pool: list[_Worker] = []
    try:
        pool = [_Worker(limit_s) for _ in range(max(1, min(workers, len(items))))]
        for worker in pool:
            worker.give(pending.pop())
        while any(w.index is not None for w in pool):
            busy = [w for w in pool if w.index is not None]
            wait = None
            if limit_s is not None:
                wait = max(0.0, min(w.started + limit_s for w in busy) - time.monotonic())
            ready = select.select([w.results for w in busy], [], [], wait)[0]
            now = time.monotonic()
            for k, worker in enumerate(pool):
                if worker.index is None:
                    continue
                index = worker.index
                if worker.results in ready:
                    try:
                        reply = worker.reply()
                    except EOFError:  # the worker died (a crash in the solver)
                        if timed_out is None:
                            raise RuntimeError("a worker process ended without an answer") from None
                        worker.stop()
                        worker = pool[k] = _Worker(limit_s)
                        reply = ("ok", timed_out(items[index], None))
                    if reply is None:
                        continue
                    status, value = reply
                    if status == "error":
                        raise RuntimeError(f"in a worker process: {value}")
                    results[index] = value
                    if until is not None and until(index, value):
                        return results  # the rest is not needed: the workers are stopped below
                elif limit_s is not None and now - worker.started >= limit_s:
                    worker.stop(kill=True)
                    worker = pool[k] = _Worker(limit_s)
                    results[index] = timed_out(items[index], limit_s)
                else:
                    continue
                if pending:
                    worker.give(pending.pop())
        return results
    finally:
        for worker in pool:
            worker.stop(kill=True)
        _WORK = None
