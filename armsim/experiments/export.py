"""Deploy a controller: export it as dependency-free C (``controllers.codegen``), check the C
against the Python controller sample by sample, and run the compiled code in the loop.

* :func:`export` writes ``NAME.h`` and ``NAME.c`` (the microcontroller's two files),
  ``NAME_vectors.txt`` (the inputs and the Python controller's outputs of a recorded
  closed-loop run: random steps, payload changes, sensor noise), ``NAME_test.c`` (a harness
  that replays them through ``NAME_step``), ``NAME_batch.c`` (host-side entry points for N
  arms; not for the microcontroller), ``report.{md,json}`` (the harness's largest error,
  flash and RAM, time per call) and ``manifest.json``; it compiles the harness with the
  system's C compiler (``cc -std=c99 -Wall -Wextra -Werror -O2``) and runs it.
* :class:`CController` is the compiled code loaded with ctypes (a shared library of
  ``NAME.c`` and ``NAME_batch.c``), a controller like the Python ones: ``reset()`` and
  ``compute(t_s, reference_rad, measured_rad)``, floats for one arm, (N,) arrays for N arms
  in one C call. The registry names it ``c:NAME`` (``c:ann``, ``c:pid2dof``, ...; option
  ``precision``, float32 by default), so every command that takes a controller runs it,
  the scoreboard beside its Python original.

The C-in-the-loop controller and its compiling live in ``controllers.cloop``.
"""

from __future__ import annotations

import hashlib
import io
import math
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from armsim.config import ExperimentConfig
from armsim.errors import ExportError, UserError, cut
from armsim.io import atomic_write_json, atomic_write_text
from armsim.plant import Plant
from armsim.references import RandomStepsReference
from controllers import codegen, registry
from controllers.cloop import (  # noqa: F401 - the export's compiler and C controller
    BATCH,
    CFLAGS,
    COMPILER_TIMEOUT_S,
    CController,
    batch_source,
    compiler,
    exportable,
    library,
)
from controllers.cloop import compile_c as _cc

TOLERANCE_V = {"float64": 1e-9, "float32": 1e-3}  # the harness's bar per precision
# A law whose float32 replay needs a wider bar, and why (measured on the default vectors):
# ctff-adaptive's payload law integrates its integrator at gamma_i ~ 100 kg/(V^2*s), so float32's
# rounding of the reference model's state at each step (about 1e-7 rad of model error for a
# second, integrated by the PI and then by the payload law; open loop in a replay, where no
# feedback pulls the estimate back) moves p_hat by about 0.01 kg over 20 s: 2.8e-3 V at most
# for ctff-adaptive-tuned, 3.6e-3 V for -robust (0.13 % of the run's largest voltage).
# Rounding the inputs alone to float32 moves the Python law itself by 7.9e-4 V. float64 is
# exact (0 V). In the loop the feedback closes it: c:ctff-adaptive-tuned scores within 0.2 %.
# neural-fly's coefficients integrate the same rounding through the composite law (its tracking
# term on the feedback's voltage, its prediction error on the filtered signals): 6.9e-3 V at most
# on the default vectors (seed 0; 2.0e-3 and 9.9e-4 V on seeds 1 and 2; float64 1.5e-13 V);
# rounding the inputs alone to float32 moves the Python law by 1.9e-3 V on seed 0's.
FLOAT32_TOLERANCE_V = {"ctff-adaptive": 5e-3, "neural-fly": 1e-2}
# the recorded run of the test vectors: random steps (RandomStepsReference's default seed 0),
# 1e-3 rad of sensor noise (the scoreboard's noise-1e-3 variant), payload changes
VECTOR_DURATION_S = 20.0
VECTOR_NOISE_STD_RAD = 1e-3
VECTOR_PAYLOAD_KG = 0.5
VECTOR_PAYLOAD_EVENTS = ((5.0, 1.2), (10.0, 0.0), (15.0, 1.5))


def tolerance_v(controller: str, precision: str) -> float:
    """The harness's bar (V) for a controller exported in ``precision``."""
    if precision == "float32":
        return FLOAT32_TOLERANCE_V.get(controller, TOLERANCE_V["float32"])
    return TOLERANCE_V[precision]


def sha256(path: Path | str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# -- the source controller ---------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    """The Python controller an export starts from.

    Attributes:
        name: its registered name (``pid``, ``ctff-adaptive``, ``ann``, ... one of
            ``controllers.codegen.EXPORTABLE``).
        options: its options (a gains file's, or ``checkpoint``).
        dt_s: the call period (s).
        voltage_limit_v: the supply (V).
        provenance: lines naming the gains or checkpoint file and its SHA-256.
    """

    name: str
    options: dict
    dt_s: float
    voltage_limit_v: float
    provenance: tuple[str, ...] = ()

    def build(self):
        return registry.make_controller(self.name, self.dt_s, self.voltage_limit_v,
                                        options=self.options)


def source(name: str, *, gains: str | Path | None = None, checkpoint: str | Path | None = None,
           dt_s: float | None = None, voltage_limit_v: float | None = None) -> Source:
    """The controller to export, checked: an exportable name, with a gains file (pid, pid2dof,
    ctff, ctff-adaptive) or a checkpoint (ann, ann-adaptive, ann-mrc, neural-fly); ``name`` may
    be a gains file itself (``ctff-adaptive-tuned``), as everywhere a controller is named.

    Raises:
        UserError: a controller that is not exportable, a gains file of another controller,
            a checkpoint for a controller that reads none, a bad file.
    """
    g = None
    if gains is None and name is not None and name not in exportable():
        try:
            named = registry.choice(name)
        except UserError:  # not a controller at all: refused below, as not exportable
            named = None
        if named is not None and named.gains is not None:
            gains, name = name, None
    if gains is not None:
        g = registry.choice(str(gains)).gains or registry.read_gains(gains)
        name = name or g.controller
    if name not in exportable():
        raise codegen.not_exportable(name)
    base = ExperimentConfig()
    dt = base.sim.control_dt_s if dt_s is None else float(dt_s)
    vmax = base.motor.supply_voltage_v if voltage_limit_v is None else float(voltage_limit_v)
    options, lines = {}, []
    if g is not None:
        if g.controller != name:
            raise UserError(f"--gains {gains} holds gains of {g.controller}, not of "
                            f"--controller {name}")
        options = dict(g.options)
        lines += [f"gains file {shown(g.path)} ({g.name})", f"  sha256 {sha256(g.path)}"]
    if checkpoint is not None:
        if "checkpoint" not in registry.options_of(name):
            takers = [n for n in exportable() if "checkpoint" in registry.options_of(n)]
            raise UserError(f"--checkpoint applies to {', '.join(takers)} only; the controller "
                            f"is {name}")
        options["checkpoint"] = str(checkpoint)
    src = Source(name, options, dt, vmax)
    ctrl = src.build()  # a bad checkpoint or option fails here, before any output
    info = getattr(ctrl, "info", {}) or {}
    if "checkpoint" in info:
        lines += [f"checkpoint {shown(info['checkpoint'])}",
                  f"  sha256 {sha256(info['checkpoint'])}"]
        weights = (info.get("checkpoint_meta") or {}).get("weights_sha256")
        if weights:
            lines.append(f"  weights sha256 {weights}")
    return replace(src, provenance=tuple(lines))


def shown(path: Path | str) -> str:
    """A path as the generated comments name it: relative to the repository (or the working
    folder) when inside it."""
    path = Path(path).resolve()
    for root in (Path(__file__).resolve().parents[2], Path.cwd()):
        if path.is_relative_to(root):
            return str(path.relative_to(root))
    return str(path)


def generate(src: Source, precision: str = "float32"):
    """The generated code (``controllers.codegen.CCode``) of a source controller."""
    return codegen.generate(src.build(), precision, call_period_s=src.dt_s,
                                       provenance=src.provenance)


# -- the test vectors ----------------------------------------------------------------------
@dataclass
class Vectors:
    """A recorded closed-loop run: the controller's inputs and outputs at every call."""

    reference_rad: np.ndarray
    measured_rad: np.ndarray
    voltage_v: np.ndarray
    config: dict

    def __len__(self) -> int:
        return len(self.voltage_v)


class _Recorder:
    """A controller that passes every call to another and records it."""

    def __init__(self, controller) -> None:
        self.controller, self.name = controller, getattr(controller, "name", "controller")
        self.calls: list[tuple[float, float, float]] = []

    def reset(self) -> None:
        self.controller.reset()
        self.calls.clear()

    def compute(self, t_s, reference_rad, measured_rad):
        u = self.controller.compute(t_s, reference_rad, measured_rad)
        self.calls.append((reference_rad, measured_rad, u))
        return u


def vector_config(src: Source, duration_s: float = VECTOR_DURATION_S, seed: int = 0,
                  noise_std_rad: float = VECTOR_NOISE_STD_RAD) -> ExperimentConfig:
    """The recorded run: random steps (+-0.7 rad held 1-3 s, seeded), 0.5 kg changed to 1.2,
    0 and 1.5 kg at a quarter, half and three quarters of the run, Gaussian sensor noise."""
    base = ExperimentConfig()
    events = tuple((t * duration_s / VECTOR_DURATION_S, kg) for t, kg in VECTOR_PAYLOAD_EVENTS)
    return base.with_(controller=src.name, options=src.options,
                      arm=replace(base.arm, payload_kg=VECTOR_PAYLOAD_KG),
                      sensor=replace(base.sensor, noise_std_rad=noise_std_rad),
                      sim=replace(base.sim, duration_s=duration_s, control_dt_s=src.dt_s,
                                  seed=seed),
                      reference=RandomStepsReference(seed=seed), payload_events=events)


def record(src: Source, cfg: ExperimentConfig | None = None) -> Vectors:
    """Run the Python controller in the loop and record its inputs and outputs."""
    cfg = cfg or vector_config(src)
    rec = _Recorder(src.build())
    plant = Plant(cfg.arm, cfg.motor, cfg.sensor, cfg.sim)
    plant.run(rec, cfg.reference, faults=cfg.all_faults)
    r, y, u = (np.array(c, dtype=float) for c in zip(*rec.calls, strict=True))
    return Vectors(r, y, u, cfg.to_dict())


def write_vectors(path: Path, vectors: Vectors, name: str) -> None:
    """The text file the harness reads: ``#`` comment lines, then one call per line:
    reference_rad measured_rad voltage_v (Python's), each %.17g (exact doubles)."""
    buf = io.StringIO()
    buf.write(f"# armsim test vectors of {name}: {len(vectors)} calls of a closed-loop run "
              f"(random steps, payload changes, sensor noise; manifest.json)\n"
              f"# reference_rad measured_rad voltage_v (the Python controller's output)\n")
    np.savetxt(buf, np.column_stack([vectors.reference_rad, vectors.measured_rad,
                                     vectors.voltage_v]), fmt="%.17g")
    atomic_write_text(path, buf.getvalue())


# -- host-side C: the harness and the batched entry points ------------------------------------
HARNESS = r"""/* @N@_test.c: replays the inputs of a recorded closed-loop run through @N@_step and
 * compares every output with the Python controller's (generated by armsim).
 *
 *   cc -std=c99 -Wall -Wextra -Werror -O2 -o @N@_test @N@_test.c @N@.c -lm
 *   ./@N@_test @N@_vectors.txt TOLERANCE_V
 *
 * Prints the largest |C - Python| (V) and its sample; exits 1 above TOLERANCE_V, 2 on bad
 * input. Vectors: '#' comment lines, then "reference_rad measured_rad voltage_v" per call. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "@N@.h"

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s VECTORS TOLERANCE_V\n", argv[0]);
        return 2;
    }
    char *end;
    const double tol = strtod(argv[2], &end);
    if (*end != '\0' || !(tol >= 0.0)) {
        fprintf(stderr, "%s: TOLERANCE_V must be a number >= 0, got '%s'\n", argv[0], argv[2]);
        return 2;
    }
    FILE *f = fopen(argv[1], "r");
    if (f == NULL) {
        perror(argv[1]);
        return 2;
    }
    @N@_state s;
    @N@_reset(&s);
    char line[512];
    long n = 0, at = -1, lineno = 0;
    double worst = -1.0;
    while (fgets(line, sizeof line, f) != NULL) {
        ++lineno;
        if (line[0] == '#' || line[0] == '\n')
            continue;
        double r, y, u;
        if (sscanf(line, "%lf %lf %lf", &r, &y, &u) != 3) {
            fprintf(stderr, "%s:%ld: expected reference_rad measured_rad voltage_v\n",
                    argv[1], lineno);
            fclose(f);
            return 2;
        }
        const double c = (double)@N@_step(&s, (@N@_real)r, (@N@_real)y);
        double err = fabs(c - u);
        if (err != err)
            err = INFINITY; /* a NaN fails */
        if (err > worst) {
            worst = err;
            at = n;
        }
        ++n;
    }
    fclose(f);
    if (n == 0) {
        fprintf(stderr, "%s: no samples\n", argv[1]);
        return 2;
    }
    printf("@N@: %ld samples, max |C - Python| = %.3e V at sample %ld (tolerance %.3e V, "
           "%s); state %u bytes\n", n, worst, at, tol, worst <= tol ? "pass" : "FAIL",
           (unsigned)sizeof s);
    return worst <= tol ? 0 : 1;
}
"""

def host_files(code) -> dict[str, str]:
    """``NAME_test.c`` and ``NAME_batch.c`` of generated code."""
    return {f"{code.name}_test.c": HARNESS.replace("@N@", code.name),
            f"{code.name}_batch.c": batch_source(code)}


def _write_sources(code, folder: Path) -> None:
    for fname, text in {**code.files, **host_files(code)}.items():
        atomic_write_text(folder / fname, text)


def build_harness(code, folder: Path) -> Path:
    """Compile ``NAME_test`` in ``folder`` (which holds the sources)."""
    exe = folder / f"{code.name}_test"
    _cc([*CFLAGS, "-o", exe.name, f"{code.name}_test.c", f"{code.name}.c", "-lm"], folder)
    return exe


@dataclass(frozen=True)
class HarnessResult:
    max_error_v: float
    passed: bool
    output: str


def run_harness(exe: Path, vectors_path: Path, tolerance_v: float) -> HarnessResult:
    """Run the harness: its largest error (V) and whether it is within the tolerance."""
    proc = subprocess.run([str(exe), str(vectors_path), repr(float(tolerance_v))],
                          capture_output=True, text=True, timeout=COMPILER_TIMEOUT_S)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode not in (0, 1) or "max |C - Python| = " not in out:
        raise ExportError(f"{exe.name} failed ({proc.returncode}): {cut(out, 500)}")
    err = float(out.split("max |C - Python| = ")[1].split()[0])
    return HarnessResult(err, proc.returncode == 0, out)


def object_sizes(code, folder: Path) -> dict:
    """``size`` of ``NAME.o`` (this machine's compiler at -O2): text (code and constants),
    data, bss, in bytes; None where ``size`` is missing."""
    _cc([*CFLAGS, "-c", "-o", f"{code.name}.o", f"{code.name}.c"], folder)
    tool = shutil.which("size")
    if tool is None:
        return {"text": None, "data": None, "bss": None}
    out = subprocess.run([tool, "-B", f"{code.name}.o"], cwd=folder, capture_output=True,
                         text=True, timeout=30, check=True).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


# -- the compiled controller in the loop ----------------------------------------------------
# -- the export ------------------------------------------------------------------------------
def time_per_call(ctrl: CController, vectors: Vectors, repeats: int = 5) -> float:
    """Seconds per ``NAME_step`` call, the best of ``repeats`` replays of the vectors."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        ctrl.replay(vectors.reference_rad, vectors.measured_rad)
        best = min(best, time.perf_counter() - t0)
    return best / len(vectors)


def python_time_per_call(src: Source, vectors: Vectors, calls: int = 5000) -> float:
    """Seconds per ``compute`` call of the Python controller on the same inputs."""
    ctrl = src.build()
    ctrl.reset()
    n = min(calls, len(vectors))
    r, y = vectors.reference_rad[:n].tolist(), vectors.measured_rad[:n].tolist()
    t0 = time.perf_counter()
    for k in range(n):
        ctrl.compute(k * src.dt_s, r[k], y[k])
    return (time.perf_counter() - t0) / n


@dataclass
class Report:
    """What :func:`export` found, one row per precision."""

    name: str
    rows: list[dict]
    files: list[Path]


def check(code, folder: Path, vectors_path: Path, tolerance_v: float) -> HarnessResult:
    """Compile the harness in ``folder`` (which holds the sources) and run it."""
    return run_harness(build_harness(code, folder), vectors_path, tolerance_v)


def export(src: Source, out: Path, precision: str = "float32", *,
           duration_s: float = VECTOR_DURATION_S, seed: int = 0,
           log=print) -> Report:
    """Write the export of ``src`` to ``out`` and check it (see the module docstring).

    Raises:
        UserError: no C compiler.
        ExportError: generated code that does not compile, or a harness over the tolerance
            (both bugs of the generator).
    """
    compiler()
    code = generate(src, precision)
    name = code.name
    cfg = vector_config(src, duration_s, seed)
    vectors = record(src, cfg)
    out = Path(out)
    _write_sources(code, out)
    vpath = out / f"{name}_vectors.txt"
    write_vectors(vpath, vectors, src.name)
    tol = tolerance_v(src.name, precision)
    with tempfile.TemporaryDirectory(prefix="armsim-export-") as tmp:
        build = Path(tmp)
        _write_sources(code, build)
        result = check(code, build, vpath, tol)
        sizes = object_sizes(code, build)
    log(result.output)
    if not result.passed:
        raise ExportError(f"{name}: the C code differs from Python by "
                           f"{result.max_error_v:.3e} V (> {tol:g} V): a bug of "
                           f"controllers/codegen.py")
    ctrl = CController(code, 1, src.build())
    real_bytes = 4 if precision == "float32" else 8
    row = {"controller": src.name, "precision": precision, "samples": len(vectors),
           "max error vs Python (V)": result.max_error_v, "tolerance (V)": tol,
           "constants (B)": code.constants * real_bytes, "state (B)": ctrl.state_bytes,
           "text (B)": sizes["text"], "data (B)": sizes["data"], "bss (B)": sizes["bss"],
           "C per call (ns)": time_per_call(ctrl, vectors) * 1e9,
           "Python per call (us)": python_time_per_call(src, vectors) * 1e6}
    files = write_report(out, src, code, [row], cfg)
    return Report(name, [row], [*(out / f for f in {**code.files, **host_files(code)}), vpath,
                                *files])


def write_report(out: Path, src: Source, code, rows: list[dict], cfg: ExperimentConfig
                 ) -> list[Path]:
    from armsim.results import manifest, markdown_table

    name = code.name
    md = "\n".join([
        f"# {src.name} exported as C ({code.precision})", "",
        f"Call `{name}_reset` once, then `{name}_step(&state, reference_rad, measured_rad)` "
        f"every {code.call_period_s:g} s; it returns volts (duty = V / "
        f"{src.voltage_limit_v:g} V).", "",
        markdown_table(rows), "",
        f"max error vs Python: the harness `{name}_test` on `{name}_vectors.txt` (a closed-loop "
        f"run of the Python controller). Flash is about text + data of `{name}.o` (this "
        f"machine's `cc -O2`, x86-64; a microcontroller's compiler differs); RAM is the state "
        f"(one per motor, the caller's) plus the stack; constants: the `static const` values "
        f"in `{name}.c`. Time per call: `{name}_step` on this machine, in a C loop over the "
        f"vectors (best of 5), beside the Python controller's `compute`.", ""])
    paths = [out / "report.md", out / "report.json", out / "manifest.json"]
    atomic_write_text(paths[0], md)
    atomic_write_json(paths[1], rows)
    atomic_write_json(paths[2], manifest(cfg.to_dict(), export={
        "controller": src.name, "options": src.options, "precision": code.precision,
        "call_period_s": code.call_period_s, "provenance": list(src.provenance),
        "compiler": " ".join(["cc", *CFLAGS]),
        "files_sha256": {f: hashlib.sha256(t.encode()).hexdigest()
                         for f, t in code.files.items()}}))
    return paths
