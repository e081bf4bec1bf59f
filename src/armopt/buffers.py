"""CasADi functions called through a function buffer: the arguments read in place.

A plain call of a CasADi ``Function`` from Python converts every numpy argument
to a ``DM`` through SWIG's overload dispatch: about 20 us for each argument
whatever its size, plus 0.05 us an entry (measured here, CasADi 3.8: a
606-entry vector 57 us, read in place 4 us). The IPOPT call of a 50-interval
reach has eight arguments, so its conversions were 0.4 ms of a 5 ms solve.
``Function.buffer()`` reads and writes contiguous float64 memory instead;
:class:`Buffered` wraps it for dense arguments and results, with the same
numbers bit for bit. A buffer holds one evaluation's memory, so each thread
gets its own (a dask worker may run several problems in threads of one
process; armopt's own workers are processes).
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np


class Buffered:
    """``function`` called on numpy arrays through one function buffer.

    Arguments are taken in CasADi's column-major order (a numpy array of the
    argument's shape, or its entries flattened column by column); results come
    back as new 2-D arrays of their CasADi shapes, as ``np.asarray`` of a plain
    call's results. Every argument and result must be dense."""

    def __init__(self, function: ca.Function):
        sparse = [function.name_in(i) for i in range(function.n_in()) if not function.sparsity_in(i).is_dense()]
        sparse += [function.name_out(i) for i in range(function.n_out()) if not function.sparsity_out(i).is_dense()]
        if sparse:
            raise ValueError(f"{function.name()}: not dense: {', '.join(sparse)}")
        self.function = function
        self.names = function.name_in()
        self.sizes_in = [function.numel_in(i) for i in range(function.n_in())]
        self.rows_in = [function.size1_in(i) for i in range(function.n_in())]
        self.shapes_out = [function.size_out(i) for i in range(function.n_out())]
        # what :meth:`call` passes for an argument not given (the buffer only reads it)
        self._defaults = [np.full(size, _DEFAULTS.get(name, 0.0)) for name, size in zip(self.names, self.sizes_in)]
        self._local = threading.local()

    def _pair(self):
        """This thread's buffer and its evaluation."""
        try:
            return self._local.pair
        except AttributeError:
            self._local.pair = self.function.buffer()
            return self._local.pair

    def __call__(self, *args) -> list[np.ndarray]:
        if len(args) != len(self.sizes_in):
            raise TypeError(f"{self.function.name()}: {len(self.sizes_in)} arguments, got {len(args)}")
        # The arrays must outlive the evaluation: the buffer holds only their addresses.
        inputs = [_entries(value, size, rows, name) for value, size, rows, name in zip(args, self.sizes_in, self.rows_in, self.names)]
        outputs = [np.empty(rows * cols) for rows, cols in self.shapes_out]
        buffer, evaluate = self._pair()
        for i, value in enumerate(inputs):
            buffer.set_arg(i, memoryview(value))
        for i, value in enumerate(outputs):
            buffer.set_res(i, memoryview(value))
        evaluate()
        return [value.reshape((rows, cols), order="F") for value, (rows, cols) in zip(outputs, self.shapes_out)]

    def stats(self) -> dict:
        """The statistics of this thread's last evaluation (a solver's iterations,
        status). Unlike a plain call's, the function-call counters and times
        (``n_call_*``, ``t_wall_*``, ``t_proc_*``) add up over the buffer's evaluations."""
        return self._pair()[0].stats()

    def call(self, **kwargs) -> dict:
        """By argument name, as ``function(**kwargs)``: a missing argument is zero,
        except that a solver's bounds default to unbounded (as CasADi's own call)."""
        args = [kwargs.get(name, default) for name, default in zip(self.names, self._defaults)]
        return dict(zip(self.function.name_out(), self(*args)))


#: the default values of a solver's arguments other than zero (CasADi's nlpsol)
_DEFAULTS = {"lbx": -np.inf, "ubx": np.inf, "lbg": -np.inf, "ubg": np.inf}


def _entries(value, size: int, rows: int, name: str) -> np.ndarray:
    """``value``'s entries in column-major order as a contiguous float64 vector of
    ``size``; a scalar fills it, and a column of ``rows`` entries fills every
    column (as CasADi's own call repeats it: a mapped function's shared data)."""
    if np.isscalar(value):
        return np.full(size, float(value))
    array = np.asarray(value, dtype=float)
    flat = array.ravel(order="F")
    if flat.size == size:
        return flat if flat.flags.c_contiguous else np.ascontiguousarray(flat)
    if flat.size == 1:
        return np.full(size, float(flat[0]))
    if flat.size == rows and size % rows == 0:
        return np.tile(flat, size // rows)
    raise ValueError(f"argument {name}: {size} entries expected, got shape {array.shape}")
