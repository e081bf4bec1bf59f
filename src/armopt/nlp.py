"""The collocation NLP: built once per structure, solved many times with new data.

A :class:`Structure` is everything that shapes the NLP's graph (method, mesh,
actuation, free or fixed duration, how many obstacles, whether the elbow is
bounded, which solver). Everything else is data passed at solve time: the arm's
parameters, start and goal states, the fixed duration, the cost weights and the
obstacles go in as NLP parameters ``p``; torque and velocity limits and the
duration bounds are variable bounds. So a second problem of the same structure
costs no construction at all (:func:`build` is cached).
"""

from __future__ import annotations

import functools
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from . import compiled, layout, transcription
from .buffers import Buffered
from .assembly import assemble
from .compiled import compiler, has_compiler
from .errors import ArmoptError
from .layout import OBSTACLE_PARAMETERS, Parameters, bodies, separation_layout
from .stages import stage

__all__ = [
    "MAX_WALL_TIME_S", "OBSTACLE_PARAMETERS", "Built", "Parameters", "Structure", "bodies", "build", "compiler",
    "has_compiler", "separation_layout",
]

INF = np.inf
#: IPOPT's wall-time limit for one solve [s] (``solver_options`` may change it);
#: a solve that reaches it returns with status ``time-limit``.
MAX_WALL_TIME_S = 120.0


@dataclass(frozen=True)
class Structure:
    method: str
    intervals: int
    degree: int | None
    actuation: str
    free_duration: bool
    #: the obstacles' shapes in order (``circle``, ``box``, ``wall``); an int means that many circles
    obstacles: tuple
    elbow_limits: bool
    torque_limits: bool = False
    velocity_limits: bool = False
    #: joint ranges on the absolute angles (``limits.angles``), held densely
    angle_limits: bool = False
    #: a bound on each motor torque's rate (``limits.torque_rate``), held densely
    torque_rate_limits: bool = False
    solver: str = "ipopt"
    #: extra solver options, as sorted (key, value) pairs of the solver's own dict
    options: tuple = ()
    #: expand the whole NLP to SX and let CasADi differentiate it: several times
    #: slower to build, no faster to solve. Otherwise (either solver) the
    #: derivatives are one stage's SX derivatives mapped over the stages and assembled.
    expand: bool = False
    #: ``implicit``: accelerations are variables and ``M qdd + c + G = S tau`` holds
    #: at each point; ``explicit``: ``qdd = M^-1 (S tau - c - G)`` is substituted.
    dynamics: str = "explicit"
    #: Hermite-Simpson in compressed form: each midpoint state is the Hermite
    #: cubic's, an expression of the interval's ends, not a variable held to it
    #: by a row (the same NLP in fewer variables and rows; which form a problem
    #: gets: armopt.localsolve.compressed). No effect on the other schemes.
    compressed: bool = False
    #: compile the per-stage functions (the hot part of every evaluation) to C
    #: with the system's compiler: ~1 s more to build, solves 1.2x to 1.4x faster.
    jit: bool = False
    #: ``arm``: both link capsules keep out of the obstacles, through separating
    #: lines (docs/collision.md); ``end-effector``: the tip point only.
    collision: str = "arm"
    #: each separating line also separates the obstacle from the bodies at the
    #: neighbouring point in time (docs/collision.md, "Between the points")
    swept: bool = True
    #: via points or the goals of a sequence (docs/phases.md): ``phases`` on, one
    #: :class:`armopt.phases.Junction` per phase boundary; off and empty for a plain reach
    phases: bool = False
    junctions: tuple = ()
    #: how the phases' durations add up: ``fixed`` or ``free`` (rows hold the sum), or ``""``
    phase_total: str = ""

    def __post_init__(self):
        if isinstance(self.obstacles, int):
            object.__setattr__(self, "obstacles", ("circle",) * self.obstacles)
        object.__setattr__(self, "obstacles", tuple(self.obstacles))




def _compiled_options(folder: str) -> dict:
    """Options that compile a per-stage SX function with CasADi's shell compiler,
    writing its source and objects into ``folder`` and leaving their removal to
    us (:func:`build` has checked that there is a compiler)."""
    cc = compiler()
    return {
        "cse": True,
        "jit": True,
        "compiler": "shell",
        "jit_name": "stage",
        "jit_cleanup": False,
        "jit_options": {"compiler": cc, "flags": ["-O1"], "verbose": False, "directory": folder, "cleanup": False},
    }



@dataclass
class Built:
    """A built NLP and the maps between its vectors and the trajectory."""

    structure: Structure
    scheme: transcription.Scheme
    parameters: Parameters
    solver: ca.Function
    #: index arrays into the decision vector, per block name: shape (N, size)
    index: dict
    #: index of the final stage's blocks, per block name: shape (size,)
    last: dict
    #: the blocks' descriptions, per name
    components: dict
    lbg: np.ndarray
    ubg: np.ndarray
    #: the plain effort integral (the scheme's quadrature) of a solution: effort(x, p)
    effort: ca.Function
    #: monomial coefficients of the interpolants, all stages: (S_k, W_k, p) -> (4 x N(dx+1), 2 x N(du+1))
    coefficients: ca.Function
    #: the stage-major matrix layout: n_state rows of s_k on top of w_k, N columns
    n_state: int
    n_stage: int
    build_time_s: float
    nx: int
    #: each interval's effort quadrature of a solution: stage_efforts(x, p) -> (1, N)
    stage_efforts: ca.Function | None = None
    #: whether its functions are compiled to C (``structure.jit`` asks; a failed compiler leaves them not)
    compiled: bool = False
    #: the blocks that are the next stage's own (the compact layout's next node): not variables of their own
    aliases: frozenset = frozenset()

    @functools.cached_property
    def solve_call(self) -> Buffered:
        """The solver called through a function buffer (:mod:`armopt.buffers`:
        0.4 ms less a solve at N = 50 than a keyword call's conversions)."""
        return Buffered(self.solver)

    @functools.cached_property
    def coefficients_call(self) -> Buffered:
        return Buffered(self.coefficients)

    @functools.cached_property
    def effort_call(self) -> Buffered:
        return Buffered(self.effort)

    # The decision vector's layout, for a problem (armopt.layout): callers never index it.
    def pack(self, problem, winding, duration: float, margins=None) -> np.ndarray:
        """The NLP's data ``p`` for ``problem``, its goal in winding class ``winding``,
        at ``duration`` [s]; ``margins`` [m] (bodies, obstacles) inflate the clearances."""
        return layout.pack(self, problem, winding, duration, margins)

    def bounds(self, problem) -> tuple[np.ndarray, np.ndarray]:
        """The bounds ``(lbx, ubx)`` on the decision vector: limits, durations, holds."""
        return layout.bounds(self, problem)

    def mesh(self, problem) -> np.ndarray:
        """The problem's mesh on this NLP's intervals (uniform if their count differs), shape (N,)."""
        return layout.mesh_for(self, problem)

    def guess_vector(self, problem, guess) -> np.ndarray:
        """The decision vector of a :class:`armopt.searchspace.Guess`, its torques by inverse dynamics."""
        return layout.guess_vector(self, problem, guess)

    def initial_vector(self, sample, duration: float, mesh=None, problem=None) -> np.ndarray:
        """The decision vector of a motion ``sample(t)`` (see :func:`armopt.layout.initial_vector`)."""
        return layout.initial_vector(self, sample, duration, mesh, problem)

    def trajectory(self, x: np.ndarray, p: np.ndarray, duration: float):
        """A solution ``x`` as the scheme's own polynomials (a :class:`armopt.trajectory.Trajectory`)."""
        return layout.trajectory(self, x, p, duration)

    def duration(self, problem, x: np.ndarray) -> float:
        """The duration [s] of a solution ``x``: the problem's, or the solution's when free."""
        return layout.duration(self, problem, x)


def _solver_options(structure: Structure, equality: list[bool]) -> dict:
    if structure.solver == "ipopt":
        return {
            "print_time": False,
            "expand": True,
            # armopt reads no multipliers of the parameters: 0.2 ms a solve at N = 50
            "calc_lam_p": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                # IPOPT's default tolerance: the cost agrees with tol = 1e-10 to
                # ~1e-10 relative, far below the discretisation error, one
                # iteration sooner on most problems.
                "tol": 1e-8,
                "acceptable_tol": 1e-6,
                "max_iter": 500,
                # Every solve has a bound in time as well as in iterations.
                "max_wall_time": MAX_WALL_TIME_S,
                "mu_strategy": "adaptive",
                "hessian_approximation": "exact",
                # MUMPS's permuting scaling (a maximum matching before each
                # symbolic factorisation) costs 3 to 10% of a solve from N = 25
                # to 400 and buys nothing here: on the 634 goals of the goal
                # map (local solves) 632 costs are the same to 1e-6 and 2 lower
                # without it (docs/performance.md). Without it MUMPS's own
                # choice of ordering turns, on large systems (Radau-3 at N = 400,
                # Hermite-Simpson at N = 800), to one that made those solves
                # 1.6 to 1.7x slower; approximate minimum fill, its choice on the
                # smaller ones (the goal map's costs are the same bit for bit),
                # keeps them 0.87 to 1.01x what they were with the scaling.
                "mumps_permuting_scaling": 0,
                "mumps_pivot_order": 2,
                # MUMPS's diagonal scaling, not its automatic choice (an
                # iterative row and column scaling at every factorisation):
                # 0.94 to 0.99x the solve from N = 25 to 400 (HS, Radau-3), the
                # same iterations; the goal map's 634 costs the same to 1e-6 but
                # two, 4e-6 and 1e-5 higher on a refined mesh one interval
                # longer; the global bench's 16 plans the same. No scaling, or
                # row and column scaling, moved goal (-1.2, 1.6) from 203 to 862.
                "mumps_scaling": 1,
            },
        }
    if structure.solver == "fatrop":
        return {
            "print_time": False,
            "expand": True,
            "structure_detection": "auto",
            "equality": equality,
            "calc_lam_p": False,
            # fatrop stalls short of 1e-10 on problems with active bounds.
            "fatrop": {"print_level": 0, "tol": 1e-8, "max_iter": 500},
        }
    raise ValueError(f"solver must be ipopt or fatrop, got {structure.solver!r}")



@functools.lru_cache(maxsize=64)
def build(structure: Structure) -> Built:
    """Build (once per structure) the NLP and its solver.

    One stage's equations are an SX function; the NLP maps it over the stages
    in MX, so construction and derivatives cost one stage's worth of symbolic
    work, and the stage-major vectors keep fatrop's stage structure. With
    ``jit`` the stage's functions are compiled to C, once per machine
    (:mod:`armopt.compiled`: a later build loads the library in a millisecond).
    """
    if not structure.jit:
        return _build(structure, {"cse": True})
    if not has_compiler():
        raise ArmoptError(f"transcription.jit: true (or --jit) needs a C compiler: no {compiler()!r} on this machine (set CC, or turn jit off)")
    if not structure.expand and not structure.phases:
        return _build(structure, {"cse": True}, _compile_stage)
    # Where CasADi differentiates the NLP, CasADi's own jit compiles each
    # function as it is made: its C source and objects are needed only during
    # the build. They go into a folder of their own, removed when the build
    # ends: never into the user's folder, and not left behind by batch
    # workers, which exit without CasADi's clean-up.
    with tempfile.TemporaryDirectory(prefix="armopt-jit-") as folder:
        return _build(structure, _compiled_options(folder))


def _compile_stage(functions: list) -> list | None:
    """The stage's functions from the compiled library of the cache, else
    compiled into a temporary folder (the cache is off, or cannot be
    written); None if the compiler fails (:func:`armopt.compiled.compiled`
    warns once): the functions are then evaluated in CasADi's virtual
    machine, the same numbers more slowly."""
    loaded = compiled.compiled(functions)
    if loaded is None and not compiled.failed():
        with tempfile.TemporaryDirectory(prefix="armopt-jit-") as folder:
            loaded = compiled.compiled(functions, Path(folder))  # loaded before the folder goes
    return loaded


def _build(structure: Structure, function_options: dict, compile=None) -> Built:
    """The layout, the stage, the assembly over the mesh, then the solver."""
    started = time.perf_counter()
    # A torque-rate limit needs a torque continuous at the nodes (Radau's are not, by default).
    scheme = transcription.get(structure.method, structure.degree, continuous_torque=structure.torque_rate_limits)
    N = structure.intervals
    parameters = Parameters(structure.obstacles, N, bodies(structure), len(structure.junctions) if structure.phases else None)
    stages = layout.stage_layout(structure, scheme)
    one = stage(structure, scheme, parameters, stages, function_options)
    nlp = assemble(structure, parameters, stages, one, function_options, compile)

    options = _solver_options(structure, nlp.equality)
    for key, value in structure.options:
        if key == "max_wall_time" and structure.solver == "fatrop":
            continue  # fatrop has no such option: armopt.run bounds it (run.wall_limit)
        options[structure.solver][key] = value
    if nlp.derivatives is not None:
        derivatives, values_of = nlp.derivatives
        # Both solvers' interfaces look their functions up in the function
        # cache before they make their own (fatrop takes no derivative options).
        if structure.solver == "fatrop":
            options["cache"] = {**derivatives, **values_of}
        else:
            options.update(derivatives)
            options["cache"] = values_of
        options["expand"] = False  # the derivatives are mapped SX functions already
    solver = ca.nlpsol("armopt", structure.solver, {"x": nlp.x, "p": nlp.P, "f": nlp.objective, "g": nlp.g}, options)

    index, last = layout.index_maps(stages, N)
    return Built(
        structure=structure,
        scheme=scheme,
        parameters=parameters,
        solver=solver,
        index=index,
        last=last,
        components={name: c for name, c in stages.components.items() if name in index or name in last},
        lbg=nlp.lbg,
        ubg=nlp.ubg,
        effort=nlp.effort,
        coefficients=nlp.coefficients,
        build_time_s=time.perf_counter() - started,
        nx=int(nlp.x.numel()),
        n_state=stages.n_state,
        n_stage=stages.n_stage,
        stage_efforts=nlp.stage_efforts,
        compiled=nlp.compiled or (structure.jit and nlp.derivatives is None),
        aliases=frozenset(stages.aliases),
    )
