"""Compiled kernels: the per-step laws of armsim and controllers, compiled by numba.

Every law that runs for every arm every step (the coupled motor step, the encoder, the
faults' rows, the recording and the built-in control laws) is written once, as a numba
function (:data:`kernel`: ``@njit(nogil=True, cache=True)``), on Python floats for one arm
and called in a loop over the arms of a batch. Python calls the same compiled functions
(``CoupledMotor.start``, ``PID.compute``, ...), so there is no second form of any law.

* ``nogil``: a kernel runs without the GIL, so the shards of ``armsim.shards`` step truly in
  parallel in threads.
* ``cache``: the machine code is kept beside the source (``__pycache__/*.nbi, *.nbc``), so
  only the first run on a machine pays the compile (``python scripts/bench.py`` reports both).
* The arithmetic is IEEE double with no fast-math and no fused multiply-add, as Python's, so a
  kernel gives the bits the same expression gives on Python floats.

The plant's rollout (``armsim.plant``) runs whole episodes compiled, ``mj_step`` included: it
calls MuJoCo's C ``mj_step`` by name from the library the bindings load (:data:`mj_step`,
with the ``_address`` of the bindings' MjModel and MjData). A controller with a compiled law
(:class:`CompiledLaw`) is sampled inside that loop through a C function pointer of the
signature :data:`CONTROLLER_SIG` (:func:`call_law`; the controller's ``compute`` calls the
same C entry:
:class:`LawCall`); any other controller (a Python plug-in) is called from Python at each
control instant between compiled stretches of physics.

Why numba rather than C: the laws stay Python source, readable beside their docstrings and
runnable as Python (``kernel.py_func``), with no build step; the
cost is the compile on a machine's first run and numba's start-up in every process (both in
``python scripts/bench.py``). One limit: a MuJoCo *error* (not a warning: NaN states and bad
controls are warnings, which the loop reads) inside ``mj_step`` called from compiled code
cannot become a Python exception and ends the process; in ``mj_step`` that is an arena too
small for the model (MJCF ``<size memory=...>``).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from llvmlite import binding as _llvm
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.core.extending import intrinsic

kernel = functools.partial(njit, nogil=True, cache=True)
# the small helpers below, inlined where they are called: a quarter less compile time than
# compiling each for every signature it meets
helper = functools.partial(njit, nogil=True, cache=True, inline="always")


def _load_mujoco() -> None:
    """Make libmujoco's symbols visible to compiled code: the library the bindings already
    loaded (the same file, so the same copy in memory)."""
    here = os.path.dirname(mujoco.__file__)
    libs = sorted(glob.glob(os.path.join(here, "libmujoco.so*"))
                  + glob.glob(os.path.join(here, "libmujoco*.dylib"))
                  + glob.glob(os.path.join(here, "mujoco.dll")))
    if not libs:
        raise ImportError(f"armsim.jit: no MuJoCo library next to the bindings in {here}")
    _llvm.load_library_permanently(libs[0])


_load_mujoco()
# void mj_step(const mjModel* m, mjData* d), the pointers as integers (MjModel._address)
mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))

_f8p = types.CPointer(types.float64)
# void law(n_arms, t_s, reference*, measured*, volts_out*, params*, state*)
CONTROLLER_SIG = types.void(types.intp, types.float64, _f8p, _f8p, _f8p, _f8p, _f8p)


@dataclass(frozen=True)
class CompiledLaw:
    """A controller's law as the plant's compiled loop calls it: ``fn`` (a numba ``cfunc`` of
    :data:`CONTROLLER_SIG`) reads ``params`` and reads and writes ``state``, the controller's
    own arrays (float64, C order; a run leaves the controller in the state it ends in)."""

    fn: object
    params: np.ndarray
    state: np.ndarray


def controller_cfunc(law):
    """The C entry of a controller law ``law(n, t, reference, measured, out, params, state)``
    (arrays of n, params and state flat float64 arrays), compiled on first use and cached."""
    holder: list = []

    def get():
        if not holder:
            holder.append(cfunc(CONTROLLER_SIG, nopython=True, cache=True)(law))
        return holder[0]

    return get


_CALL = ctypes.CFUNCTYPE(None, ctypes.c_ssize_t, ctypes.c_double, *[ctypes.c_void_p] * 5)


def _no_call() -> None:
    return None


class LawCall:
    """A controller's compiled law called from Python (its ``compute``): the same C entry the
    plant's loop calls, on the controller's own ``params`` and ``state`` (kept here, so their
    addresses stay valid), for ``n`` arms.

    Calling it with (t_s, reference, measured) (floats for one arm, else (n,) arrays) returns
    the volts (a float for one arm, else a new (n,) array).
    """

    def __init__(self, law: CompiledLaw, n: int) -> None:
        self.params, self.state, self.n = law.params, law.state, n
        self._io = np.zeros((3, n))  # reference, measured, volts
        self._fn = _CALL(law.fn.address)
        rows = [address(self._io[i]) for i in range(3)]
        self._args = (n, *rows, address(self.params), address(self.state))
        self._cfunc = law.fn  # keeps the compiled code alive

    def __reduce__(self):
        # a controller travels pickled (to a shard's worker process) without its entry,
        # which it makes again at its next compute
        return _no_call, ()

    def __call__(self, t_s: float, reference_rad, measured_rad):
        io, (n, r, y, out, p, s) = self._io, self._args
        io[0], io[1] = reference_rad, measured_rad
        self._fn(n, t_s, r, y, out, p, s)
        return float(io[2, 0]) if n == 1 else io[2].copy()


@helper
def clip(x, low, high):
    """x clipped to [low, high] (``armsim.ops``' scalar clip)."""
    return low if x < low else (high if x > high else x)


def as_rows(rows: int, n: int, values=None) -> np.ndarray:
    """A (rows, n) float64 C-order array (zeros, or ``values`` broadcast)."""
    out = np.zeros((rows, n))
    if values is not None:
        out[:] = values
    return out


@intrinsic
def _f8_pointer(typingctx, address):
    """A float64* from an integer address."""
    sig = types.CPointer(types.float64)(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def _i4_pointer(typingctx, address):
    """An int32* from an integer address."""
    sig = types.CPointer(types.int32)(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def _i8_pointer(typingctx, address):
    """An int64* from an integer address."""
    sig = types.CPointer(types.int64)(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def call_law(typingctx, address, n, t_s, reference, measured, volts, params, state):
    """Call the compiled controller law at ``address`` (a C function of
    :data:`CONTROLLER_SIG`, e.g. ``cfunc.address``) with the other arguments (float64
    pointers). The address travels as an integer: typing a function object at every call
    from Python would cost about 50 us."""
    sig = types.void(address, n, t_s, reference, measured, volts, params, state)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [context.get_value_type(a)
                                               for a in CONTROLLER_SIG.args])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, args[1:])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _address_of(typingctx, pointer):
    """The integer address of a pointer."""
    sig = types.intp(pointer)

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], context.get_value_type(types.intp))

    return sig, codegen


@helper
def address_of(pointer):
    """The address a pointer holds, as an integer (for offsets into a flat array)."""
    return _address_of(pointer)


@helper
def f8_pointer(address):
    return _f8_pointer(address)


@helper
def f8_array(address, shape):
    """The float64 array of ``shape`` at ``address`` (C order), a view."""
    return carray(_f8_pointer(address), shape)


@helper
def i4_array(address, shape):
    """The int32 array of ``shape`` at ``address`` (C order), a view."""
    return carray(_i4_pointer(address), shape)


@helper
def i8_array(address, shape):
    """The int64 array of ``shape`` at ``address`` (C order), a view."""
    return carray(_i8_pointer(address), shape)


def address(array: np.ndarray) -> int:
    """The address of a C-contiguous array's first element (for a pointer table)."""
    if not array.flags.c_contiguous:
        raise ValueError("a pointer table needs C-contiguous arrays")
    return array.ctypes.data
