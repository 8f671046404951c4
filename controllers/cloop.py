"""The C-in-the-loop controller: a controller's generated C (``controllers.codegen``)
compiled by the system's C compiler into a shared library and loaded with ctypes, as a
controller like the Python ones (``c:NAME`` in the registry: ``c:ann``, ``c:pid2dof``, ...;
option ``precision``, float32 by default), so every command that takes a controller runs it.

This is the one module of ``controllers`` that starts a process: the compiler (``cc -std=c99
-Wall -Wextra -Werror -O2``), once per process and code, in a temporary folder removed at
exit. The export command (``scripts/export_controller.py``) writes the microcontroller's
files and checks the C against Python with the same compiler settings.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import inspect
import math
import shutil
import subprocess
import tempfile
import typing
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from armsim.errors import ExportError, UserError, cut
from controllers import codegen, registry

CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
COMPILER_TIMEOUT_S = 120


def exportable() -> tuple[str, ...]:
    return registry.exportable()


def compiler() -> str:
    """The system's C compiler ``cc``.

    Raises:
        UserError: none on PATH (one line: what to install).
    """
    cc = shutil.which("cc")
    if cc is None:
        raise UserError("no C compiler: `cc` is not on PATH; install one (Debian/Ubuntu: "
                        "apt-get install gcc)")
    return cc


def compile_c(args: list[str], cwd: Path) -> None:
    """Run the compiler; a failure (generated code that does not compile) is a bug."""
    proc = subprocess.run([compiler(), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=COMPILER_TIMEOUT_S)
    if proc.returncode:
        raise ExportError(f"cc {' '.join(args)} failed ({proc.returncode}): "
                           f"{cut(proc.stderr.strip(), 2000)}")


BATCH = r"""/* @N@_batch.c: host-side entry points for armsim's ctypes loader (generated; not
 * for the microcontroller): the size of a state, and N states reset or stepped in one call. */
#include <stddef.h>

#include "@N@.h"

size_t @N@_state_size(void) { return sizeof(@N@_state); }

void @N@_reset_n(@N@_state *s, int n)
{
    for (int k = 0; k < n; ++k)
        @N@_reset(&s[k]);
}

/* One call of N controllers (arm k: state s[k]); inputs and output in double. */
void @N@_step_n(@N@_state *s, int n, const double *reference_rad, const double *measured_rad,
                double *voltage_v)
{
    for (int k = 0; k < n; ++k)
        voltage_v[k] = (double)@N@_step(&s[k], (@N@_real)reference_rad[k],
                                        (@N@_real)measured_rad[k]);
}

/* n successive calls of one controller (the timing loop). */
void @N@_replay(@N@_state *s, int n, const double *reference_rad, const double *measured_rad,
                double *voltage_v)
{
    for (int k = 0; k < n; ++k)
        voltage_v[k] = (double)@N@_step(s, (@N@_real)reference_rad[k],
                                        (@N@_real)measured_rad[k]);
}
"""

def batch_source(code) -> str:
    """``NAME_batch.c``: the host-side entry points of generated code."""
    return BATCH.replace("@N@", code.name)


_BUILD: dict = {"dir": None, "libs": {}}


def _build_dir() -> Path:
    if _BUILD["dir"] is None:
        path = Path(tempfile.mkdtemp(prefix="armsim-c-"))
        atexit.register(shutil.rmtree, path, True)
        _BUILD["dir"] = path
    return _BUILD["dir"]


def library(code) -> ctypes.CDLL:
    """The shared library of ``NAME.c`` and ``NAME_batch.c`` (built once per process and
    code, in a temporary folder removed at exit)."""
    files = {**code.files, f"{code.name}_batch.c": batch_source(code)}
    key = hashlib.sha256(repr((sorted(files.items()), CFLAGS)).encode()).hexdigest()[:16]
    if key not in _BUILD["libs"]:
        folder = _build_dir() / key
        folder.mkdir(exist_ok=True)
        for fname, text in files.items():
            (folder / fname).write_text(text)
        compile_c([*CFLAGS, "-shared", "-fPIC", "-o", f"lib{code.name}.so", f"{code.name}.c",
             f"{code.name}_batch.c", "-lm"], folder)
        _BUILD["libs"][key] = ctypes.CDLL(str(folder / f"lib{code.name}.so"))
    return _BUILD["libs"][key]


class CController:
    """Generated C code, compiled and loaded with ctypes, as a controller: ``reset()`` and
    ``compute(t_s, reference_rad, measured_rad)`` -> volts (floats for one arm; (N,) arrays
    for N arms, stepped by one C call). ``NAME_step`` counts its calls (ann-mrc samples every
    ``sample_time_s`` by that count), so ``compute`` must be called every
    ``code.call_period_s``, as the plant does; ``t_s`` is not used.

    Args:
        code: the generated code (``controllers.codegen.CCode``).
        n_arms: arms driven at once.
        source: the Python controller it was generated from (for :meth:`describe` and the
            reference model the metrics use).
    """

    def __init__(self, code, n_arms: int = 1, source=None) -> None:
        self.code, self.n_arms = code, int(n_arms)
        self.name = f"c:{code.controller}"
        self.dt_s = code.call_period_s
        self.voltage_limit_v = float(getattr(source, "voltage_limit_v", math.nan))
        self.reference_model = getattr(source, "reference_model", None)
        self._source_description = source.describe() if hasattr(source, "describe") else {}
        lib = library(code)
        real = ctypes.c_float if code.precision == "float32" else ctypes.c_double
        n = code.name
        getattr(lib, f"{n}_state_size").restype = ctypes.c_size_t
        self.state_bytes = int(getattr(lib, f"{n}_state_size")())
        self._reset_n = getattr(lib, f"{n}_reset_n")
        self._reset_n.argtypes = (ctypes.c_void_p, ctypes.c_int)
        self._step = getattr(lib, f"{n}_step")
        self._step.argtypes, self._step.restype = (ctypes.c_void_p, real, real), real
        for fn in ("step_n", "replay"):
            f = getattr(lib, f"{n}_{fn}")
            f.argtypes = (ctypes.c_void_p, ctypes.c_int, *(ctypes.c_void_p,) * 3)
            f.restype = None
        self._step_n, self._replay = getattr(lib, f"{n}_step_n"), getattr(lib, f"{n}_replay")
        self._states = ctypes.create_string_buffer(self.state_bytes * self.n_arms)
        self._ptr = ctypes.addressof(self._states)
        self.reset()

    def __reduce__(self):  # a worker process rebuilds the library from the code
        return (_rebuild, (self.code, self.n_arms, self.voltage_limit_v, self.reference_model,
                           self._source_description))

    def reset(self) -> None:
        self._reset_n(self._ptr, self.n_arms)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self.n_arms == 1:
            return self._step(self._ptr, reference_rad, measured_rad)
        r = np.ascontiguousarray(np.broadcast_to(reference_rad, (self.n_arms,)), dtype=float)
        y = np.ascontiguousarray(np.broadcast_to(measured_rad, (self.n_arms,)), dtype=float)
        u = np.empty(self.n_arms)
        self._step_n(self._ptr, self.n_arms, r.ctypes.data, y.ctypes.data, u.ctypes.data)
        return u

    def replay(self, reference_rad: np.ndarray, measured_rad: np.ndarray) -> np.ndarray:
        """Reset arm 0 and run it through the inputs in one C call (the timing loop)."""
        r = np.ascontiguousarray(reference_rad, dtype=float)
        y = np.ascontiguousarray(measured_rad, dtype=float)
        u = np.empty(len(r))
        self._reset_n(self._ptr, 1)
        self._replay(self._ptr, len(r), r.ctypes.data, y.ctypes.data, u.ctypes.data)
        return u

    def describe(self) -> dict:
        return {"name": self.name, "dt_s": self.dt_s, "voltage_limit_v": self.voltage_limit_v,
                "precision": self.code.precision, "sample_time_s": self.code.sample_time_s,
                "c_sha256": {f: hashlib.sha256(t.encode()).hexdigest()
                             for f, t in self.code.files.items()},
                "compiler": " ".join(["cc", *CFLAGS]), "state_bytes": self.state_bytes,
                "source": self._source_description}


def _rebuild(code, n_arms, voltage_limit_v, reference_model, description) -> CController:
    source = SimpleNamespace(voltage_limit_v=voltage_limit_v, reference_model=reference_model,
                             describe=lambda: description)
    return CController(code, n_arms, source)


def compiled(source_name: str, dt_s: float, voltage_limit_v: float, n_arms: int = 1,
             precision: str = "float32", **options) -> CController:
    """The registry's ``c:NAME`` controller: ``NAME`` built with its options, exported at the
    call period ``dt_s`` in ``precision`` and compiled."""
    ctrl = registry.make_controller(source_name, dt_s, voltage_limit_v, options=options)
    code = codegen.generate(ctrl, precision, call_period_s=dt_s)
    return CController(code, n_arms, ctrl)


class _Compiled:
    """``COMPILED.ann_mrc``: the factory of ``c:ann-mrc``, with ``ann-mrc``'s options and
    ``precision`` in its signature (so the registry checks them as for any controller)."""

    def __getattr__(self, attr: str):
        names = {n.replace("-", "_"): n for n in exportable()}
        if attr not in names:
            raise AttributeError(attr)
        name = names[attr]
        base = registry.resolve(registry.spec(name).entry_point)
        target = base.__init__ if inspect.isclass(base) else base
        params = [p for k, p in inspect.signature(target).parameters.items()
                  if k not in ("self", "n_arms")]
        prec = inspect.Parameter("precision", inspect.Parameter.KEYWORD_ONLY, default="float32",
                                 annotation=str)
        n_arms = inspect.Parameter("n_arms", inspect.Parameter.KEYWORD_ONLY, default=1,
                                   annotation=int)

        def factory(**kwargs) -> CController:
            return compiled(name, **kwargs)

        factory.__signature__ = inspect.Signature(
            [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params] + [prec, n_arms])
        factory.__annotations__ = {**typing.get_type_hints(target), "precision": str,
                                   "n_arms": int}
        factory.__doc__ = f"{name} exported to C and compiled (controllers.cloop)"
        setattr(self, attr, factory)
        return factory


COMPILED = _Compiled()
