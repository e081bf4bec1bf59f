"""The NLP's stage functions compiled to C once per machine, and kept.

The functions the solver evaluates at every iteration are one stage's SX
functions mapped over the mesh (:mod:`armopt.assembly`). Compiled to C they
evaluate about 30% faster than in CasADi's virtual machine (measured on the
search's screens: 0.49 against 0.35 ms an iteration), but gcc takes 0.2 to
0.3 s. A stage's code does not depend on the number of intervals, so a few
libraries serve every problem: each is compiled once, into a cache folder,
and loaded (under a millisecond) by every later build, in this process or any
other.

The library's name is a hash of its functions' serialised form (CasADi's own
exact description of each expression graph, 3x quicker to make than the C
source, which only a compile needs), the compiler, its flags, the machine and
the CasADi version, so a changed model or transcription gets a library of its
own and a stale one is never loaded. It is written under a
temporary name, flushed to disk and renamed into place, with a record of its
own hash beside it, so processes compiling the same library at once (a
batch's workers) do not see each other's half-written files, and a library
that does not match its record (cut short by a full disk or a crash) is
compiled again, never loaded: a truncated shared library can crash the
process that maps it.

The folder: ``$ARMOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/armopt``, else
``~/.cache/armopt`` (an absolute path, else no cache); ``ARMOPT_CACHE_DIR=off``
turns the cache off (and with it the compiled default; ``transcription.jit:
true`` then compiles in a temporary folder at every build). A read-only cache
is read with ``jit: true`` (``auto`` leaves a cache it cannot write: it would compile at
every build). A compiler that fails or runs past :data:`COMPILE_TIMEOUT_S` is not
asked again by the same process (one warning says why).
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import threading
import time
import warnings
from pathlib import Path

import casadi as ca

#: gcc's flags: -O1 compiles the Hessian's long straight-line code several
#: times faster than -O2 for the same evaluation speed (measured by CasADi's
#: jit defaults); no -ffast-math and no fused multiply-adds, so the results are
#: CasADi's own, bit for bit, on any machine.
FLAGS = ("-O1", "-ffp-contract=off", "-shared", "-fPIC")
#: what a library links against (after its source on the command line)
LIBRARIES = ("-lm",)
#: gcc's time limit for one library [s]: a bound on every step of a build
COMPILE_TIMEOUT_S = 120.0
#: libraries kept in the cache folder; past this the least recently used go
#: (each is 40 to 200 kB; a changed armopt or CasADi makes new ones)
MAX_LIBRARIES = 200
#: a compile's working folder left this long [s] is a killed process's: removed
STALE_WORK_S = 3600.0

#: compilers that failed in this process, and why (not asked again)
_FAILED: dict[str, str] = {}


class CompileError(Exception):
    """The compiler failed or ran past its time limit (a filesystem error is an OSError)."""


def compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``."""
    return os.environ.get("CC") or "gcc"


def has_compiler() -> bool:
    return _on_path(compiler().split()[0])


@functools.lru_cache(maxsize=8)
def _on_path(program: str) -> bool:  # 0.1 ms a look, asked at every solve
    return shutil.which(program) is not None


def failed() -> bool:
    """Whether this process's compiler failed (it is not asked again)."""
    return compiler() in _FAILED


def available() -> bool:
    """Whether compiled libraries can be made and kept here (``jit: auto``): a
    compiler that has not failed, and a cache folder that can be written (else
    ``auto`` would compile in a temporary folder at every build)."""
    folder = cache_dir()
    return folder is not None and has_compiler() and not failed() and _writable(str(folder))


@functools.lru_cache(maxsize=8)
def _writable(folder: str) -> bool:
    """Whether ``folder``, or the nearest folder above it that exists, can be written."""
    path = Path(folder)
    while not path.exists() and path != path.parent:
        path = path.parent
    return os.access(path, os.W_OK | os.X_OK)


def serves(jit) -> bool:
    """Whether the audit's integrations of a problem whose ``transcription.jit``
    is ``jit`` are compiled: unless it says false, where the cache serves."""
    return jit is not False and available()


def cache_dir() -> Path | None:
    """The cache folder (see the module's text), or None when it is turned off
    or cannot be named (no home folder: a relative path)."""
    environ = os.environ
    return _cache_dir(environ.get("ARMOPT_CACHE_DIR"), environ.get("XDG_CACHE_HOME"), environ.get("HOME"))


@functools.lru_cache(maxsize=8)
def _cache_dir(given: str | None, xdg: str | None, home: str | None) -> Path | None:  # asked at every solve
    if given is not None:
        if given.strip().lower() in ("", "off", "0", "none"):
            return None
        folder = Path(given).expanduser()
    else:
        base = xdg or os.path.join(os.path.expanduser("~"), ".cache")
        folder = Path(base) / "armopt"
    return folder if folder.is_absolute() else None


#: how :func:`source` generates a library's code, part of its name (a change of
#: these must not load a library generated the old way)
GENERATOR = ("armopt_stage", (("with_header", False),))


def source(functions: list[ca.Function]) -> str:
    """The C source of ``functions``, one library."""
    generator = ca.CodeGenerator(GENERATOR[0], dict(GENERATOR[1]))
    for function in functions:
        generator.add(function)
    return generator.dump()


def library_path(functions: list[ca.Function], folder: Path) -> Path:
    """Where the library of ``functions`` is kept in ``folder``. Named by their
    serialised form: the C source the name once hashed took 22 of a first
    solve's 91 ms to generate (the audit's kernel alone 15 ms, 5.5 serialised),
    which every fresh process and batch worker paid before loading a library."""
    digest = hashlib.sha256()
    for function in functions:
        digest.update(function.serialize().encode())
        digest.update(b"\0")
    key = "\0".join([digest.hexdigest(), repr(GENERATOR), compiler(), " ".join(FLAGS), " ".join(LIBRARIES), platform.system(), platform.machine(),
                     ca.__version__])
    return folder / f"armopt-stage-{hashlib.sha256(key.encode()).hexdigest()[:24]}.so"


def _record(library: Path) -> Path:
    return library.with_suffix(".sha256")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(library: Path) -> bool:
    """Whether ``library`` is whole: its bytes match the record written beside it."""
    try:
        return _record(library).read_text().strip() == _digest(library)
    except OSError:
        return False


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


def _compile(code: str, target: Path) -> None:
    """Compile ``code`` into ``target`` and its record: built in a working
    folder beside it, flushed to disk, then renamed into place. Raises
    CompileError if the compiler fails, OSError if the folder does."""
    import subprocess  # here: 5 ms of import that a build from the cache does not need
    import tempfile

    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="armopt-cc-", dir=target.parent) as work:
        c_file = Path(work) / "stage.c"
        c_file.write_text(code)
        built = Path(work) / target.name
        try:
            subprocess.run(
                [*compiler().split(), *FLAGS, str(c_file), "-o", str(built), *LIBRARIES],
                check=True, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S,
            )
        except subprocess.TimeoutExpired:
            raise CompileError(f"{compiler()} ran past {COMPILE_TIMEOUT_S:g} s") from None
        except subprocess.CalledProcessError as error:
            said = (error.stderr or "").strip().splitlines()
            raise CompileError(f"{compiler()} failed (exit {error.returncode}){': ' + said[-1] if said else ''}") from None
        except OSError as error:  # the compiler could not be run at all
            raise CompileError(f"{compiler()}: {error}") from None
        data = built.read_bytes()
        _write_synced(built, data)
        record = Path(work) / _record(target).name
        _write_synced(record, hashlib.sha256(data).hexdigest().encode())
        os.replace(built, target)
        os.replace(record, _record(target))


def compiled(functions: list[ca.Function], folder: Path | None = None) -> list[ca.Function] | None:
    """``functions`` (SX functions with distinct names) loaded from their
    compiled library, compiling it first if the cache has none whole; None if
    that cannot be done here (no compiler, no cache folder, a compiler that
    failed, a folder that cannot be written): the caller then evaluates them
    as they are."""
    folder = cache_dir() if folder is None else folder
    if folder is None or not has_compiler() or failed():
        return None
    target = library_path(functions, folder)
    intact = _intact(target)
    code = None if intact else source(functions)  # a generator's error is raised, as a bug of ours
    try:
        if intact:
            try:
                os.utime(target)  # recently used: kept by _prune (a read-only cache is read all the same)
            except OSError:
                pass
        else:
            _compile(code, target)
            _prune(folder)
        return [ca.external(f.name(), str(target)) for f in functions]
    except CompileError as error:
        _FAILED[compiler()] = str(error)
        warnings.warn(f"{error}; the NLP's functions are not compiled in this process (transcription.jit)", stacklevel=2)
        return None
    except (OSError, RuntimeError):  # the folder cannot be written, or the library not loaded
        return None


#: :func:`one`'s loaded functions in this process, by the function's id, the
#: cache folder and the compiler (each with its function, so that the id stays its own)
_ONE: dict = {}
_ONE_LOCK = threading.Lock()


def one(function: ca.Function) -> ca.Function:
    """``function`` compiled (:func:`compiled`) where that can be done here,
    else as it is: the same numbers either way. A library once loaded is kept
    for the process: the audit maps one interval's kernel over every mesh size
    a refinement or a search meets, and each lookup makes its key (5 ms). Where
    it could not be compiled, it is asked again (a failed compiler is not)."""
    key = (id(function), str(cache_dir()), compiler())
    with _ONE_LOCK:
        entry = _ONE.get(key)
    if entry is not None:
        return entry[1]
    loaded = compiled([function])
    if loaded is None:
        return function
    with _ONE_LOCK:
        while len(_ONE) >= 64:
            _ONE.pop(next(iter(_ONE)))
        _ONE[key] = (function, loaded[0])
    return loaded[0]


def _prune(folder: Path, keep: int | None = None) -> None:
    """Remove all but the ``keep`` (default :data:`MAX_LIBRARIES`) most recently
    used libraries of ``folder`` (with their records), and the working folders
    of compiles killed midway. Another process may be loading a library: a
    loaded one stays mapped, and a removed one is compiled again when asked."""
    keep = MAX_LIBRARIES if keep is None else keep
    used = []
    for library in folder.glob("armopt-stage-*.so"):
        try:
            used.append((library.stat().st_mtime, library))
        except OSError:  # removed meanwhile by another process
            pass
    for _, old in sorted(used, reverse=True)[keep:]:
        for path in (old, _record(old)):
            try:
                path.unlink()
            except OSError:
                pass
    now = time.time()
    for work in folder.glob("armopt-cc-*"):
        try:
            if now - work.stat().st_mtime > STALE_WORK_S:
                shutil.rmtree(work, ignore_errors=True)
        except OSError:
            pass
