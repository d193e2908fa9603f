"""A CasADi function called through preallocated numpy arrays.

``Function.__call__`` converts every argument to a ``DM`` and every result
back (``np.asarray(DM)`` alone costs ~30 us); in a loop that calls the same
function a thousand times per simulated second this dominates the function's
own cost.  :meth:`casadi.Function.buffer` instead binds raw memory once, and
the call evaluates the very same function, so the numbers are identical.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction"]


class BufferedFunction:
    """Evaluate ``fun`` on its own input and output arrays.

    Parameters
    ----------
    fun : casadi.Function
        Dense inputs and outputs.

    Attributes
    ----------
    inputs, outputs : list of ndarray
        One float64 array per argument / result, shaped like the function's
        (a ``(r, c)`` matrix with ``c > 1`` is stored as a C-contiguous
        ``(c, r)`` array, i.e. CasADi's column-major layout).  Write the
        inputs in place, call, then read (copy) the outputs: the next call
        overwrites them.
    """

    def __init__(self, fun: ca.Function) -> None:
        self.fun = fun
        self.inputs = [self._array(fun.sparsity_in(i)) for i in range(fun.n_in())]
        self.outputs = [self._array(fun.sparsity_out(i)) for i in range(fun.n_out())]
        self._buffer, self._trigger = fun.buffer()
        for i, a in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(a))

    @staticmethod
    def _array(sp: ca.Sparsity) -> np.ndarray:
        if not sp.is_dense():
            raise ValueError(f"BufferedFunction needs dense arguments, got sparsity {sp.dim()}")
        r, c = sp.size1(), sp.size2()
        return np.zeros(r if c == 1 else (c, r))

    def __call__(self) -> None:
        """Evaluate on the current :attr:`inputs` into :attr:`outputs`."""
        self._trigger()
