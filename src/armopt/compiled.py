"""The NLP's stage functions compiled to C once per machine, and kept.

The functions the solver evaluates at every iteration are one stage's SX
functions mapped over the mesh (:mod:`armopt.assembly`). Compiled to C they
evaluate about 30% faster than in CasADi's virtual machine (measured on the
search's screens: 0.49 against 0.35 ms an iteration), but gcc takes about a
second. A stage's code does not depend on the number of intervals, so a few
libraries serve every problem: each is compiled once, into a cache folder,
and loaded (under a millisecond) by every later build, in this process or any
other.

The library's name is a hash of its C source, the compiler, its flags and the
CasADi version, so a changed model or transcription gets a library of its own
and a stale one is never loaded. It is written under a temporary name and
renamed into place, so processes compiling the same library at once (a
batch's workers) do not see each other's half-written files.

The folder: ``$ARMOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/armopt``, else
``~/.cache/armopt``; ``ARMOPT_CACHE_DIR=off`` turns the cache off (and with it
the compiled screen; ``transcription.jit`` then compiles in a temporary folder
at every build, as CasADi's own jit does).
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
from pathlib import Path

import casadi as ca

#: gcc's flags: -O1 compiles the Hessian's long straight-line code several
#: times faster than -O2 for the same evaluation speed (measured by CasADi's
#: jit defaults); no -ffast-math, so the results are CasADi's own, bit for bit.
FLAGS = ("-O1", "-shared", "-fPIC")
#: gcc's time limit for one library [s]: a bound on every step of a build
COMPILE_TIMEOUT_S = 120.0
#: libraries kept in the cache folder; past this the least recently used go
#: (each is 40 to 200 kB; a changed armopt or CasADi makes new ones)
MAX_LIBRARIES = 200


def compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``."""
    return os.environ.get("CC") or "gcc"


def has_compiler() -> bool:
    return _on_path(compiler().split()[0])


@functools.lru_cache(maxsize=8)
def _on_path(program: str) -> bool:  # 0.1 ms a look, asked at every solve
    return shutil.which(program) is not None


def available() -> bool:
    """Whether compiled libraries can be made and kept here (``jit: auto``)."""
    return cache_dir() is not None and has_compiler()


def cache_dir() -> Path | None:
    """The cache folder (see the module's text), or None when it is turned off."""
    given = os.environ.get("ARMOPT_CACHE_DIR")
    if given is not None:
        return None if given.strip().lower() in ("", "off", "0", "none") else Path(given).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "armopt"


def source(functions: list[ca.Function]) -> str:
    """The C source of ``functions``, one library."""
    generator = ca.CodeGenerator("armopt_stage", {"with_header": False})
    for function in functions:
        generator.add(function)
    return generator.dump()


def library_path(code: str, folder: Path) -> Path:
    key = "\0".join([code, compiler(), " ".join(FLAGS), ca.__version__])
    return folder / f"armopt-stage-{hashlib.sha256(key.encode()).hexdigest()[:24]}.so"


def _compile(code: str, target: Path) -> None:
    """Compile ``code`` into ``target``: written under a temporary name in the
    same folder, then renamed into place. Raises OSError if that fails."""
    import subprocess  # here: 5 ms of import that a build from the cache does not need
    import tempfile

    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="armopt-cc-", dir=target.parent) as work:
        c_file = Path(work) / "stage.c"
        c_file.write_text(code)
        built = Path(work) / target.name
        try:
            subprocess.run(
                [*compiler().split(), *FLAGS, str(c_file), "-o", str(built), "-lm"],
                check=True, capture_output=True, timeout=COMPILE_TIMEOUT_S,
            )
        except subprocess.SubprocessError as error:  # failed, or past its time limit
            raise OSError(f"{compiler()}: {error}") from None
        os.replace(built, target)


def compiled(functions: list[ca.Function], folder: Path | None = None) -> list[ca.Function] | None:
    """``functions`` (SX functions with distinct names) loaded from their
    compiled library, compiling it first if the cache has none; None if that
    cannot be done here (no compiler, no cache folder, a failed compile): the
    caller then evaluates them as they are."""
    folder = cache_dir() if folder is None else folder
    if folder is None or not has_compiler():
        return None
    code = source(functions)
    target = library_path(code, folder)
    try:
        if target.exists():
            os.utime(target)  # recently used: kept by _prune
        else:
            _compile(code, target)
            _prune(folder)
        return [ca.external(f.name(), str(target)) for f in functions]
    except (OSError, RuntimeError):  # _compile says a failed compiler with OSError
        return None


def _prune(folder: Path, keep: int | None = None) -> None:
    """Remove all but the ``keep`` (default :data:`MAX_LIBRARIES`) most recently
    used libraries of ``folder``. Another process may be loading one of them: a
    loaded library stays mapped, and a removed one is compiled again when asked."""
    keep = MAX_LIBRARIES if keep is None else keep
    used = []
    for library in folder.glob("armopt-stage-*.so"):
        try:
            used.append((library.stat().st_mtime, library))
        except OSError:  # removed meanwhile by another process
            pass
    for _, old in sorted(used, reverse=True)[keep:]:
        try:
            old.unlink()
        except OSError:
            pass
