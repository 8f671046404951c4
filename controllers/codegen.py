"""Dependency-free C99 from a built controller: ``pid``, ``pid2dof``, ``ctff``,
``ctff-adaptive``, ``ann``, ``ann-adaptive``, ``ann-mrc`` and ``neural-fly`` as one header and
one source file for a microcontroller (text only; ``controllers.cloop`` compiles it into a
controller, and the export command, ``scripts/export_controller.py``, checks it against Python).

:func:`generate` reads every constant from the controller object itself (the gains, the
derivative filter, the prefilter's discrete matrices, the folded network weights, the
saturation, the noise and ring schedules, the payload-estimate bounds, ctff's arm model,
ann-adaptive's prior weights and rates, neural-fly's feature layers, prior coefficients, state
filter and composite law's settings) and prints it with full
precision (``repr``: the shortest text that reads back to the same double). The C code is
the Python law statement by statement::

    NAME.h   typedef NAME_real (float or double), typedef struct NAME_state,
             void NAME_reset(NAME_state *s);
             NAME_real NAME_step(NAME_state *s, NAME_real reference_rad, NAME_real measured_rad);
    NAME.c   the constants (static const, in flash) and the law; no heap, no globals,
             nothing beyond <math.h>

**float64** mirrors the Python arithmetic operation for operation (same order, same
functions: ``pow`` where Python writes ``**``), so the outputs agree to rounding (the numpy
matrix products sum in another order: about 1e-15 V).

**float32** keeps the law but writes the reference-model prefilter about its rest at the
current reference: with the state's deviation d = x - s r (s: the state at rest per radian),

    x[k+1] = A x[k] + B r[k]   becomes   d[k+1] = d[k] + (A - I) d[k] + s (r[k] - r[k+1]),
    y_m = r + C d,   y_m' = C A_c d,   y_m'' = C A_c^2 d        (C s = 1, C A_c s = 0, ...)

the same recursion in exact arithmetic (A s + B = s). In float32 the direct form fails: at
1 ms, 1 - A[1][1] = 4.5e-6 is 75 float32 steps below 1, so the rounded matrices move the
model's static gain by 1.4e-5 (7e-6 rad at 0.5 rad, which an integral gain of 400 V/(rad*s)
ramps at 3e-3 V/s), and each addition of a small step to the state rounds. In the deviation
form (A - I) keeps its relative
precision, d decays to 0 under a held reference, and the model error y_m - y is
(r - y) + C d, the first term exact for nearby r and y. The additions to d are compensated
(Kahan): d moves by steps of about 1e-3 of itself, whose rounding would otherwise add up
over a transient (about 1e-7 rad, which a replay's integrators, open loop, carry on).
"""

from __future__ import annotations

import ast
import inspect
import math
import re
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from armsim import reference_model
from armsim.errors import UserError
from controllers import ctff
from controllers import pid as pid_law
from controllers.ann import network as ann_network
from controllers.ann.policy import NeuralFeedforwardController
from controllers.ann_adaptive import policy as ann_adaptive_policy
from controllers.ann_adaptive.policy import AdaptiveNeuralController, basis_size
from controllers.ann_mrc.policy import SAMPLE_EPS_S, NeuralModelReferenceController
from controllers.ctff import AdaptiveComputedTorque, ComputedTorque
from controllers.neural_fly import policy as nf_policy
from controllers.neural_fly.policy import NeuralFlyController
from controllers.pid import PID
from controllers.pid2dof import PID2DOF
from controllers.prefilter import ModelPrefilter
from controllers.schedules import RING_BAND_HZ, RingSchedule, noise_gain, ring_gain, scheduled_gains

EXPORTABLE = ("pid", "pid2dof", "ctff", "ctff-adaptive", "ann", "ann-adaptive", "ann-mrc",
              "neural-fly")
PRECISIONS = ("float32", "float64")
REST_TOLERANCE = 1e-9  # |C s - 1|, |C A_c s|, |C A_c^2 s + C A_c B_c| of a unit-gain model


C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split())
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_COMMENT_UNSAFE = re.compile(r"[^\x20-\x7e]|[\\?]|\*(?=/)|(?<=/)\*")
FLOAT32_MAX = float(np.finfo(np.float32).max)


def identifier(name: str) -> str:
    """``name`` if it is a C identifier that is not a keyword (every name the generator
    prints into code passes here).

    Raises:
        ValueError: anything else.
    """
    if not _IDENTIFIER.fullmatch(name) or name in C_KEYWORDS:
        raise ValueError(f"not a C identifier: {name!r}")
    return name


def comment(text) -> str:
    """``text`` made safe inside a C block comment: one line of printable ASCII, no ``\\`` or
    ``?`` (a line splice, a trigraph ``??/``) and no ``*`` beside a ``/``, so that neither
    ``*/`` nor ``/*`` can form; each character taken out becomes ``_``."""
    return _COMMENT_UNSAFE.sub("_", str(text))


def not_exportable(name: str) -> UserError:
    """The one-line error for a controller :func:`generate` cannot export."""
    from controllers.registry import exportable

    return UserError(f"controller {name} is not exportable; exportable: "
                     f"{', '.join(exportable())}")


@dataclass(frozen=True)
class CCode:
    """The generated files of one controller.

    Attributes:
        name: the C prefix (the controller's name with '-' as '_').
        controller: the registered name (``pid``, ``ann-mrc``, ...).
        precision: ``float32`` or ``float64``.
        header, source: the text of ``NAME.h`` and ``NAME.c``.
        call_period_s: the period at which ``NAME_step`` must be called (s).
        sample_time_s: the law's own sample time (s; ann-mrc: 20 ms, held in between).
        constants: how many ``NAME_real`` constants ``NAME.c`` holds.
    """

    name: str
    controller: str
    precision: str
    header: str
    source: str
    call_period_s: float
    sample_time_s: float
    constants: int

    @property
    def files(self) -> dict[str, str]:
        return {f"{self.name}.h": self.header, f"{self.name}.c": self.source}


class _Writer:
    """Collects one controller's C: constants, state fields, reset and step statements."""

    def __init__(self, name: str, precision: str) -> None:
        self.name, self.f32 = identifier(name), precision == "float32"
        self.real = f"{name}_real"
        self.consts: list[tuple[str, str, int]] = []  # (name, declaration, values)
        self.fields: list[str] = []
        self.reset: list[str] = []
        self.step: list[str] = []
        self.helpers: list[str] = []

    def lit(self, x, what: str = "a constant") -> str:
        """A C literal of exactly this double (float32: the compiler rounds it, except a value
        too small for a float, which is written as the zero it rounds to: ``-Werror`` refuses
        a nonzero literal that becomes 0).

        Raises:
            UserError: a non-finite value, or one beyond float32's range in float32.
        """
        x = float(x)
        if not math.isfinite(x):
            raise UserError(f"cannot export {what}: it is not finite ({x!r})")
        if not self.f32:
            return repr(x)
        with np.errstate(over="ignore"):
            rounded = np.float32(x)  # what the compiler makes of the literal
        if math.isinf(rounded):
            raise UserError(f"cannot export {what} = {x!r} as float32 (beyond "
                            f"+-{FLOAT32_MAX:.7g}); export with --float64")
        return repr(x if rounded != 0 else math.copysign(0.0, x)) + "f"

    def fn(self, name: str) -> str:
        """A <math.h> function of the precision (tanh or tanhf)."""
        return name + ("f" if self.f32 else "")

    def const(self, cname: str, value, note: str = "") -> None:
        note = f"  /* {comment(note)} */" if note else ""
        self.consts.append((identifier(cname), f"static const {self.real} {cname} = "
                                               f"{self.lit(value, cname)};{note}", 1))

    def array(self, cname: str, values, note: str) -> None:
        a = np.asarray(values, dtype=float)
        dims = "".join(f"[{d}]" for d in a.shape)

        def rows(x) -> str:
            if x.ndim == 1:
                items = [self.lit(v, cname) for v in x]
                lines = [", ".join(items[i:i + 4]) for i in range(0, len(items), 4)]
                return "{" + ",\n    ".join(lines) + "}"
            return "{" + ",\n   ".join(rows(r) for r in x) + "}"

        self.consts.append((identifier(cname), f"/* {comment(note)} */\nstatic const "
                                               f"{self.real} {cname}{dims} = {rows(a)};",
                            a.size))

    def field(self, decl: str, note: str) -> None:
        self.fields.append(f"    {decl};  /* {comment(note)} */")


_PREFILTER_NOTES = {
    "A00": "prefilter: the model's discrete A (zero-order hold at the control period), B, C; "
           "armsim/reference_model.py Coefficients",
    "A01": "A[0][1]", "A10": "A[1][0]", "A11": "A[1][1]", "B0": "B[0]", "B1": "B[1]",
    "C0": "C[0]", "C1": "C[1]", "CV0": "C A_c: the model's velocity y' = C A_c x (1/s)",
    "CA0": "C A_c^2: its acceleration y'' = C A_c^2 x + C A_c B_c r (1/s^2)",
    "CAR": "C A_c B_c (1/s^2)", "S0": "the state at rest per radian, (I - A)^-1 B"}
# the coefficients as C names (an argument ``c`` of armsim.reference_model's functions)
_C = reference_model.COEFFICIENT_NAMES
ZERO = None  # an argument of inline known to be 0: dropped from sums and products
_C_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Lt: "<", ast.Gt: ">",
          ast.LtE: "<=", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=", ast.And: "&&",
          ast.Or: "||"}
_C_FUNCTIONS = {"abs": "fabs", "sqrt": "sqrt", "tanh": "tanh", "sin": "sin", "cos": "cos",
                "exp": "exp"}


def inline(w: _Writer, law, args: Sequence[str | Sequence[str]],
           outs: Sequence[str]) -> list[str]:
    """C statements, one block, that compute the compiled helper ``law`` (a ``@helper`` of
    straight-line float arithmetic: assignments, ``a if c else b``, comparisons, ``and``/
    ``or``, ``abs``, ``math`` functions, ``**``, calls to other such helpers) on the C
    expressions ``args`` and assign its return values to the C lvalues ``outs``: the C form of
    a law printed from the law's own Python source, so there is no second copy of it.

    An argument given as a sequence of C expressions is an array the law reads at constant
    indices (``k[M_J0]``: an integer literal or a module-level integer of the law's module),
    each read printed as that element's expression.
    An argument given as :data:`ZERO` is a value known to be 0: a product with it, and its
    term in a sum, are left out.

    Raises:
        ValueError: a construct outside that subset.
    """
    py = getattr(law, "py_func", law)
    fdef = ast.parse(textwrap.dedent(inspect.getsource(py))).body[0]
    prefix = f"{py.__name__}_"
    names: dict[str, str] = {}
    arrays: dict[str, Sequence[str]] = {}
    body: list[str] = []

    def index(node) -> int:
        value = node.value if isinstance(node, ast.Constant) else \
            py.__globals__.get(node.id) if isinstance(node, ast.Name) else None
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail(node)
        return value

    def fail(node) -> ValueError:
        return ValueError(f"cannot print {py.__name__} as C: {ast.unparse(node)!r}")

    def expr(node) -> str:
        out = term(node)
        if out is ZERO:  # only sums and products know what a zero does
            raise fail(node)
        return out

    def term(node) -> str | None:
        """``node`` as C, or ZERO."""
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and \
                not isinstance(node.value, bool):
            return w.lit(node.value)
        if isinstance(node, ast.Name):
            if node.id in names:
                return names[node.id]
            raise fail(node)
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and \
                node.value.id in arrays:
            elements = arrays[node.value.id]
            j = index(node.slice)
            if not 0 <= j < len(elements):
                raise fail(node)
            return elements[j]
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            return f"{w.fn('pow')}({expr(node.left)}, {expr(node.right)})"
        if isinstance(node, ast.BinOp) and type(node.op) in _C_OPS:
            left, right = term(node.left), term(node.right)
            if isinstance(node.op, ast.Mult) and ZERO in (left, right):
                return ZERO
            if isinstance(node.op, ast.Add | ast.Sub) and right is ZERO:
                return left
            if isinstance(node.op, ast.Add) and left is ZERO:
                return right
            if ZERO in (left, right):
                raise fail(node)
            return f"({left} {_C_OPS[type(node.op)]} {right})"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return f"(-{expr(node.operand)})"
        if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _C_OPS:
            return f"({expr(node.left)} {_C_OPS[type(node.ops[0])]} {expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp) and type(node.op) in _C_OPS:
            return "(" + f" {_C_OPS[type(node.op)]} ".join(expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return f"({expr(node.test)} ? {expr(node.body)} : {expr(node.orelse)})"
        if isinstance(node, ast.Call) and not node.keywords:
            fname = node.func.attr if isinstance(node.func, ast.Attribute) else \
                getattr(node.func, "id", None)
            target = py.__globals__.get(fname)
            if hasattr(target, "py_func"):  # another helper: its value into a local
                local = f"{prefix}{fname}_{len(body)}"
                body.append(f"    {w.real} {local};")
                body.extend("    " + line for line in
                            inline(w, target, [expr(a) for a in node.args], [local]))
                return local
            if fname in _C_FUNCTIONS:
                return f"{w.fn(_C_FUNCTIONS[fname])}({', '.join(expr(a) for a in node.args)})"
        raise fail(node)

    def kind(node) -> str:
        return "int" if isinstance(node, ast.Compare | ast.BoolOp) else w.real

    for name, arg in zip([a.arg for a in fdef.args.args], args, strict=True):
        if arg is ZERO:
            names[name] = ZERO
            continue
        if not isinstance(arg, str):
            arrays[name] = tuple(arg)
            continue
        names[name] = prefix + name
        body.append(f"    {w.real} {prefix}{name} = {arg};")
    for stmt in fdef.body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # the docstring
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and \
                isinstance(stmt.targets[0], ast.Name):
            name, value = stmt.targets[0].id, expr(stmt.value)
            if name in names:
                body.append(f"    {names[name]} = {value};")
            else:
                names[name] = prefix + name
                body.append(f"    {kind(stmt.value)} {names[name]} = {value};")
        elif isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and \
                isinstance(stmt.targets[0], ast.Tuple) and isinstance(stmt.value, ast.Tuple) \
                and len(stmt.targets[0].elts) == len(stmt.value.elts) and all(
                    isinstance(t, ast.Name) and t.id not in names
                    for t in stmt.targets[0].elts):
            # a, b = x, y onto new names: x and y read nothing a or b names
            values = [(t.id, v, expr(v)) for t, v in zip(stmt.targets[0].elts,
                                                         stmt.value.elts, strict=True)]
            for name, node, value in values:
                names[name] = prefix + name
                body.append(f"    {kind(node)} {names[name]} = {value};")
        elif isinstance(stmt, ast.Return) and stmt.value is not None:
            values = stmt.value.elts if isinstance(stmt.value, ast.Tuple) else [stmt.value]
            if len(values) != len(outs):
                raise ValueError(f"{py.__name__} returns {len(values)} values, not {len(outs)}")
            results = [w.lit(0.0) if r is ZERO else r for r in map(term, values)]
            body.extend(f"    {out} = {res};" for out, res in zip(outs, results, strict=True))
        else:
            raise fail(stmt)
    return [f"{{  /* {py.__module__}.{py.__name__} */", *body, "}"]


def _prefilter(w: _Writer, pf: ModelPrefilter, what: str, angle: bool) -> None:
    """The reference-model prefilter (``controllers.prefilter.ModelPrefilter``): the C text of
    ``armsim.reference_model``'s ``rest_of``, ``step_of``, ``output_of`` and ``velocity_of``
    (:func:`inline`).

    Leaves in the step: ``x0, x1`` (float64: the state; float32: its deviation from rest),
    ``y_err`` = y_m - measured (rad), ``v_m`` = y_m' (rad/s) and, with ``angle``, ``y_m``
    (rad). The stored state is then the next sample's (y_m' there: ``CV0 * s->x0 + CV1 *
    s->x1``); y_m'' at this sample is :func:`_acceleration`.
    """
    k = pf.k  # armsim.reference_model.Coefficients
    for name, value in zip(reference_model.COEFFICIENT_NAMES, k.values, strict=True):
        w.const(name, value, _PREFILTER_NOTES.get(name, ""))
    w.field(f"{w.real} x0, x1", "the reference model's state" + (
        " (float32: its deviation from rest at the last reference)" if w.f32 else ""))
    w.field("int pf_started", "0 until the first call (the model starts at rest there)")
    rm, y, r, real = reference_model, "measured_rad", "reference_rad", w.real

    def law(fn, args, outs, indent="    ") -> list[str]:
        return [indent + line for line in inline(w, fn, [_C, *args], outs)]

    if not w.f32:
        w.step += [
            f"    /* {what}: controllers/prefilter.py ModelPrefilter.advance */",
            "    if (!s->pf_started) {",
            *law(rm.rest_of, [y], ["s->x0", "s->x1"], "        "),
            "        s->pf_started = 1;",
            "    }",
            f"    const {real} x0 = s->x0, x1 = s->x1;",
            *law(rm.step_of, ["x0", "x1", r], ["s->x0", "s->x1"]),
            f"    {real} y_m, v_m;",
            *law(rm.output_of, ["x0", "x1"], ["y_m"]),
            f"    const {real} y_err = y_m - {y};",
            *law(rm.velocity_of, ["x0", "x1"], ["v_m"]),
        ]
        return
    (c0, c1), (cv0, cv1), (ca0, ca1), car, (s0, s1) = k.c, k.cv, k.ca, k.car, k.rest
    cs = c0 * s0 + c1 * s1
    cvs = cv0 * s0 + cv1 * s1
    cas = ca0 * s0 + ca1 * s1 + car
    if max(abs(cs - 1.0), abs(cvs), abs(cas)) > REST_TOLERANCE:
        raise ValueError(f"the reference model is not at rest with unit gain (C s = {cs!r}, "
                         f"C A_c s = {cvs!r}); its float32 form does not apply")
    (a00, _, _, a11) = k.a
    w.const("E00", a00 - 1.0, "A - I (float32: the deviation form, see the header)")
    w.const("E11", a11 - 1.0)
    w.field(f"{real} c0, c1", "the rounding errors of x0, x1 carried to the next addition")
    w.field(f"{real} r_prev", "the reference of the last call (rad)")
    w.helpers.append("\n".join([
        "/* *sum += x, compensated (Kahan): the rounding error of each addition is carried in",
        "   *carry into the next, so that a state that moves by small steps keeps them all */",
        f"static void add({real} *sum, {real} *carry, {real} x)",
        "{",
        f"    const {real} y = x - *carry;",
        f"    const {real} t = *sum + y;",
        "    *carry = (t - *sum) - y;",
        "    *sum = t;",
        "}",
    ]))
    w.step += [
        f"    /* {what}: controllers/prefilter.py ModelPrefilter.advance, written about the",
        "       model's rest at the reference (x - S r) so that float32 keeps its static gain */",
        "    if (!s->pf_started) {",
        f"        const {real} dy = {y} - {r};",
        *law(rm.rest_of, ["dy"], ["s->x0", "s->x1"], "        "),
        "        s->pf_started = 1;",
        "    } else {",
        f"        const {real} dr = s->r_prev - {r};",
        f"        {real} shift0, shift1;",
        *law(rm.rest_of, ["dr"], ["shift0", "shift1"], "        "),
        "        add(&s->x0, &s->c0, shift0);",
        "        add(&s->x1, &s->c1, shift1);",
        "    }",
        f"    s->r_prev = {r};",
        f"    const {real} x0 = s->x0, x1 = s->x1;",
        "    add(&s->x0, &s->c0, E00 * x0 + A01 * x1);",
        "    add(&s->x1, &s->c1, A10 * x0 + E11 * x1);",
        f"    {real} y_dev, v_m;  /* y_m - r, y_m' */",
        *law(rm.output_of, ["x0", "x1"], ["y_dev"]),
        *([f"    const {real} y_m = {r} + y_dev;"] if angle else []),
        f"    const {real} y_err = ({r} - {y}) + y_dev;",
        *law(rm.velocity_of, ["x0", "x1"], ["v_m"]),
    ]


def _acceleration(w: _Writer, out: str) -> list[str]:
    """Statements that set ``out`` to y_m'' at the sample (after :func:`_prefilter`; float32:
    on the deviation from rest, where C A_c^2 s + C A_c B_c = 0 drops the reference's term)."""
    return ["    " + line for line in inline(w, reference_model.acceleration_of, [
        _C, "x0", "x1", ZERO if w.f32 else "reference_rad"], [out])]


def _pid(w: _Writer, pid: PID, error: str, feedforward: str | None) -> None:
    """``controllers.pid.PID.compute`` with the error ``error`` (an expression); leaves
    ``u`` (V, before the clip)."""
    w.const("KP", pid.kp, "PID proportional gain, V/rad (controllers/pid.py PID.kp)")
    w.const("KI", pid.ki, "integral gain, V/(rad*s) (PID.ki)")
    d_keep, d_gain = (float(pid.params[row, 0]) for row in (pid_law.D_KEEP, pid_law.D_GAIN))
    w.const("D_KEEP", d_keep, f"derivative filter memory tau_d / (tau_d + dt), "
            f"tau_d = {pid.tau_d!r} s (PID.params[D_KEEP])")
    w.const("D_GAIN", d_gain, f"kd / (tau_d + dt), kd = {pid.kd!r} V/(rad/s) "
            f"(PID.params[D_GAIN])")
    w.field(f"{w.real} integral", "the integrator (V)")
    w.field(f"{w.real} d", "the filtered derivative term (V)")
    w.field(f"{w.real} y_prev", "the last measured angle (rad)")
    w.field("int pid_started", "0 until the first call")
    y = "measured_rad"
    ff = "" if feedforward is None else f" + {feedforward}"
    w.step += [
        "    /* controllers/pid.py PID.compute: derivative on the measurement, conditional",
        "       integration (the integrator holds while the output saturates and the",
        "       increment would deepen the saturation) */",
        f"    const {w.real} e = {error};",
        "    if (!s->pid_started) {",
        f"        s->y_prev = {y};",
        "        s->pid_started = 1;",
        "    }",
        f"    s->d = D_KEEP * s->d - D_GAIN * ({y} - s->y_prev);",
        f"    s->y_prev = {y};",
        f"    const {w.real} inc = KI * e * DT;",
        f"    const {w.real} u = KP * e + s->integral + inc + s->d{ff};",
        *("    " + line for line in inline(w, pid_law.integrate, ["s->integral", "inc", "u",
                                                                 "VMAX"], ["s->integral"])),
    ]


def _clip_return(w: _Writer, value: str = "u") -> None:
    w.step.append(f"    return {value} < -VMAX ? -VMAX : ({value} > VMAX ? VMAX : {value});")


def _emit_pid(w: _Writer, c: PID) -> None:
    _pid(w, c, "reference_rad - measured_rad", None)
    _clip_return(w)


def _emit_pid2dof(w: _Writer, c: PID2DOF) -> None:
    _prefilter(w, c.prefilter, "the setpoint", angle=False)
    ff = None
    if c._feedforward:
        w.const("KFF_VEL", c.kff_vel, "feedforward of the model's velocity, V/(rad/s) "
                "(controllers/pid2dof.py PID2DOF.kff_vel)")
        w.const("KFF_ACC", c.kff_acc, "feedforward of its acceleration, V/(rad/s^2) "
                "(PID2DOF.kff_acc)")
        w.step += [f"    {w.real} a_m;", *_acceleration(w, "a_m"),
                   f"    const {w.real} ff = KFF_VEL * v_m + KFF_ACC * a_m;"]
        ff = "ff"
    else:
        w.step.append("    (void)v_m;  /* no feedforward (kff_vel = kff_acc = 0) */")
    _pid(w, c.pid, "y_err", ff)
    _clip_return(w)


def _network(w: _Writer, net, hidden_out: bool) -> None:
    """The folded network of ``controllers.ann.network`` (``parts_of``) as the helper
    ``network(z, [h,] &f0, &f1)``; with ``hidden_out`` it also writes the 2H hidden units into
    ``h`` (``hidden_of``: ann-adaptive's basis), in the same sums."""
    h2 = 2 * net.hidden
    n_in = ann_network.N_INPUTS
    defaults = inspect.signature(ann_network.features).parameters
    fs, rs = (float(defaults[k].default) for k in ("friction_factor", "resistance_factor"))
    w.const("INV_FRICTION_SPEED", 1.0 / ann_network.FRICTION_SPEED_RAD_S,
            "1 / the smooth sign's speed, s/rad (controllers/ann/network.py)")
    w.const("FRICTION_FACTOR", fs, "the features' friction factor at run time (network.features)")
    w.const("RESISTANCE_FACTOR", rs, "the features' resistance factor at run time")
    w.array("WH", net._wh, f"the hidden layer on the raw features, ({n_in}, {h2}): both "
            f"networks side by side, the input normalisation folded in "
            f"(controllers/ann/network.py InverseDynamicsNet._wh)")
    w.array("BH", net._bh, "its bias (InverseDynamicsNet._bh)")
    ao = np.asarray(net._ao)
    if np.any(ao[:net.hidden, 1]) or np.any(ao[net.hidden:, 0]):
        raise ValueError("the folded output matrix is not block-diagonal")
    w.array("AO0", ao[:net.hidden, 0], "the output weights of f0 (V), the nonzero block of "
            "InverseDynamicsNet._ao[:, 0]")
    w.array("AO1", ao[net.hidden:, 1], "of f1 (V/kg), the nonzero block of _ao[:, 1]")
    w.array("LO", net._lo, "the linear skip on the raw features (InverseDynamicsNet._lo)")
    w.array("CO", net._co, "the output offsets of f0 (V) and f1 (V/kg) (InverseDynamicsNet._co)")
    r, f, hid = w.real, w.fn, net.hidden
    ta, tb = (("h[k]", f"h[k + {hid}]") if hidden_out else
              (f"{f('tanh')}(a + BH[k])", f"{f('tanh')}(b + BH[k + {hid}])"))
    w.helpers.append("\n".join([
        "/* controllers/ann/network.py InverseDynamicsNet.parts: f0 (V) and f1 (V/kg)"
        + (";\n   h: the hidden units (network.hidden_of), f0's then f1's */" if hidden_out
           else " */"),
        f"static void network(const {r} z[{n_in}], "
        + (f"{r} h[{h2}], " if hidden_out else "") + f"{r} *f0, {r} *f1)",
        "{",
        f"    {r} s0 = {w.lit(0)}, s1 = {w.lit(0)}, l0 = {w.lit(0)}, l1 = {w.lit(0)};",
        f"    for (int k = 0; k < {hid}; ++k) {{",
        f"        {r} a = z[0] * WH[0][k], b = z[0] * WH[0][k + {hid}];",
        f"        for (int j = 1; j < {n_in}; ++j) {{",
        "            a += z[j] * WH[j][k];",
        f"            b += z[j] * WH[j][k + {hid}];",
        "        }",
        *([f"        h[k] = {f('tanh')}(a + BH[k]);",
           f"        h[k + {hid}] = {f('tanh')}(b + BH[k + {hid}]);"] if hidden_out else []),
        f"        s0 += {ta} * AO0[k];",
        f"        s1 += {tb} * AO1[k];",
        "    }",
        f"    for (int j = 0; j < {n_in}; ++j) {{",
        "        l0 += z[j] * LO[j][0];",
        "        l1 += z[j] * LO[j][1];",
        "    }",
        "    *f0 = s0 + l0 + CO[0];",
        "    *f1 = s1 + l1 + CO[1];",
        "}",
    ]))


def _noise_schedule(w: _Writer, sigma0_rad: float, ki_exponent: float, alpha: float,
                    tau_s: float, where: str, factor=None) -> None:
    """The noise-scheduled gains (``controllers.schedules.noise_gain`` and
    ``scheduled_gains``, printed from their source); leaves ``g``, ``kp``, ``ki``.
    ``factor(w)``, where given, prints a second factor on the gains between the two and
    returns the C name of the product (``g`` stays the noise factor)."""
    r = w.real
    w.const("SIGMA0", sigma0_rad, "noise level at which the gains halve, rad")
    w.const("KI_EXPONENT", ki_exponent, "the integral gain falls as g to this power")
    w.const("ALPHA", alpha, f"noise filter 1 - exp(-dt / tau), tau = {tau_s!r} s ({where})")
    w.field(f"{r} s2", "the noise variance estimate (rad^2)")
    w.field(f"{r} y1, y2", "the last two measured angles (rad)")
    w.field("int started", "0 until the first call")
    w.step += [
        f"    {r} g, kp, ki;",
        *("    " + line for line in inline(
            w, noise_gain, ["s->s2", "s->y1", "s->y2", "s->started", "measured_rad", "ALPHA",
                            "SIGMA0"], ["s->s2", "s->y1", "s->y2", "g"])),
        "    s->started = 1;",
    ]
    gain = "g" if factor is None else factor(w)
    w.step += [
        *("    " + line for line in inline(w, scheduled_gains, ["KP", "KI", gain, "KI_EXPONENT"],
                                            ["kp", "ki"])),
    ]


def _ring_schedule(w: _Writer, ring: RingSchedule, error: str) -> str:
    """The ring schedule's factor g_r (``controllers.schedules.ring_gain``, printed from its
    source; the envelope law or the ratchet) on the error sample ``error``, times the noise
    factor ``g``; returns the product's C name (``controllers.ctff.ctff_arm``: gain =
    g_n g_r)."""
    r = w.real
    w.const("RING0", ring.ring0, "a0, rad (controllers/schedules.py RingSchedule.ring0)")
    w.const("RING_HP", ring.hp, f"the band's high-pass coefficient (RingSchedule.hp; the band "
            f"{RING_BAND_HZ!r} Hz)")
    w.const("RING_LP", ring.lp, "the band's low-pass coefficient (RingSchedule.lp)")
    w.const("RING_MS_RATE", ring.ms_rate, "the mean square's rate per sample "
            "(RingSchedule.ms_rate)")
    w.const("RING_DECAY", ring.decay, "the release per sample (RingSchedule.decay)")
    w.const("RING_RATE", ring.rate, "the ratchet's rate per sample; 0: the envelope law "
            "(RingSchedule.rate)")
    w.const("RING_DETUNE_MAX", ring.detune_max, "the ratchet's largest d "
            "(RingSchedule.detune_max)")
    w.const("RING_BAND_NOISE", ring.noise_gain * ring.noise_factor, "the noise variance's "
            "share of the band's mean square, times the noise factor (RingSchedule)")
    fields = ("ring_e1", "ring_high", "ring_band", "ring_ms", "ring_envelope")
    w.field(f"{r} ring_e1, ring_high, ring_band, ring_ms", "the ring band's filters")
    w.field(f"{r} ring_envelope", "the envelope (rad) or the ratchet's detune level d")
    w.field("int ring_started", "0 until the first call")
    state = [f"s->{f}" for f in fields]
    w.step += [
        f"    {r} g_r;",
        *("    " + line for line in inline(
            w, ring_gain, [*state, "s->ring_started", error, "RING_HP", "RING_LP",
                           "RING_MS_RATE", "RING_DECAY", "RING0", "RING_RATE",
                           "RING_BAND_NOISE * s->s2", "RING_DETUNE_MAX"], [*state, "g_r"])),
        "    s->ring_started = 1;",
        f"    const {r} g_all = g * g_r;",
    ]
    return "g_all"


def _ann_model(w: _Writer, c: NeuralFeedforwardController, hidden_out: bool) -> None:
    """ann's first half (``controllers.ann.policy.model_arm``, features, the network): leaves
    ``y_m``, ``v_m``, ``a_m``, ``g``, ``kp``, ``ki``, ``z``, ``f0``, ``f1`` (and ``h``)."""
    _network(w, c.net, hidden_out)
    r, f = w.real, w.fn
    sc = c.scalars
    w.const("KP", c._kp, "proportional gain at no noise, V/rad (checkpoint scalars.kp)")
    w.const("KI", c._ki, "integral gain at no noise, V/(rad*s) (scalars.ki)")
    w.const("P0", c._p0, "initial payload estimate, kg")
    w.const("P_MIN", c._p_lo, "payload estimate bounds, kg")
    _prefilter(w, c.prefilter, "the reference model", angle=True)
    w.field(f"{r} integral", "the integrator (V)")
    w.field(f"{r} payload_kg", "the payload estimate (kg)")
    w.reset.append("    s->payload_kg = P0;")
    w.step += [
        "    /* controllers/ann/policy.py model_arm */",
        f"    const {r} a_m = (CV0 * s->x0 + CV1 * s->x1 - v_m) / DT;",
    ]
    _noise_schedule(w, c._sigma0_rad, c._ki_exponent, c._alpha, float(sc["noise_tau_s"]),
                    "NeuralFeedforwardController._alpha")
    n_in = ann_network.N_INPUTS
    w.step += [
        f"    const {r} z[{n_in}] = {{{f('sin')}(y_m), {f('cos')}(y_m), v_m, "
        f"{f('tanh')}(v_m * INV_FRICTION_SPEED), a_m, FRICTION_FACTOR, RESISTANCE_FACTOR}};",
        f"    {r} f0, f1;",
        *([f"    {r} phi[{basis_size(c.net.hidden)}];  /* the basis: h first */",
           "    network(z, phi, &f0, &f1);"] if hidden_out else ["    network(z, &f0, &f1);"]),
    ]


def _ann_feedback(w: _Writer, feedforward: str, gamma_i: str, gamma_e: str, p_max: str) -> None:
    """ann's second half (``controllers.ann.policy.feedback_arm``) with the feedforward
    ``feedforward`` and the payload law's rates and upper bound (expressions); leaves ``u``
    (V, before the clip) and ``e``."""
    r = w.real
    w.step += [
        "    /* controllers/ann/policy.py feedback_arm */",
        f"    const {r} e = y_err;",
        f"    {r} u;",
        *("    " + line for line in inline(w, pid_law.model_pi, [
            "s->integral", "e", "kp", "ki", "DT", "VMAX", feedforward], ["u", "s->integral"])),
        f"    const {r} p = s->payload_kg + DT * f1 * ({gamma_i} * s->integral + {gamma_e} * kp "
        f"* e);",
        f"    s->payload_kg = p < P_MIN ? P_MIN : (p > {p_max} ? {p_max} : p);",
    ]


def _emit_ann(w: _Writer, c: NeuralFeedforwardController) -> None:
    _ann_model(w, c, hidden_out=False)
    w.const("GAMMA_I", c._gamma_i, "payload adaptation rate on the integrator, kg/(V^2*s)")
    w.const("GAMMA_E", c._gamma_e, "payload adaptation rate on the proportional term, "
            "kg/(V^2*s)")
    w.const("P_MAX", c._p_hi)
    _ann_feedback(w, "f0 + s->payload_kg * f1", "GAMMA_I", "GAMMA_E", "P_MAX")
    _clip_return(w)


def _emit_ann_adaptive(w: _Writer, c: AdaptiveNeuralController) -> None:
    """``controllers.ann_adaptive.policy.adaptive_arm``; adapt=False is ann's law."""
    if not c.adapt:
        _emit_ann(w, c)
        return
    _ann_model(w, c, hidden_out=True)
    ad = c.adaptive
    rates = {key: float(ad[key]) for key in ann_adaptive_policy.ADAPTIVE}
    r, f = w.real, w.fn
    k, m = c.theta0.size, 2 * c.net.hidden
    w.const("INV_SIGN_SPEED", 1.0 / float(ad["sign_speed_rad_s"]), "1 / v_s, the basis's "
            "split by the sign of the model's speed, s/rad (adaptive sign_speed_rad_s)")
    w.const("ADAPT_SPEED", ad["adapt_speed_rad_s"], "v_a, the weights' speed gate, rad/s")
    w.const("RADIUS", ad["radius_v"], "rho, the projection's radius about THETA0, V")
    w.const("P_MAX", ad["payload_max_adaptive_kg"], "the payload estimate's upper bound, kg")
    w.const("GAMMA_TH", rates["gamma_theta"], "gamma, the weights' rate, 1/s")
    w.const("BETA", rates["integral_share"], "beta, the integrator's share in their error")
    w.const("LEAK", rates["leak_per_s"], "sigma, the leakage back to THETA0, 1/s")
    w.const("NOISE_EXP", rates["noise_exponent"], "m: the rate falls as g to this power")
    w.const("GAMMA_PI", rates["gamma_i_moving"], "payload rate on the integrator while "
            "moving, kg/(V^2*s)")
    w.const("GAMMA_PE", rates["gamma_e_adaptive"], "payload rate on the proportional term, "
            "kg/(V^2*s)")
    w.array("THETA0", c.theta0, f"the prior weights ({k},) (checkpoint theta0; "
            f"AdaptiveNeuralController.theta0)")
    w.field(f"{r} theta[{k}]", "the adapted weights")
    w.reset.append(f"    for (int j = 0; j < {k}; ++j) s->theta[j] = THETA0[j];")
    w.step += [
        "    /* controllers/ann_adaptive/policy.py basis_of: the hidden units and a bias, split",
        "       by the sign of the model's speed */",
        f"    phi[{m}] = {w.lit(1)};",
        f"    const {r} sv = {f('tanh')}(v_m * INV_SIGN_SPEED);",
        f"    const {r} up = {w.lit(0.5)} + {w.lit(0.5)} * sv, "
        f"down = {w.lit(0.5)} - {w.lit(0.5)} * sv;",
        f"    for (int j = 0; j < {m + 1}; ++j) {{",
        f"        phi[{m + 1} + j] = phi[j] * down;",
        "        phi[j] = phi[j] * up;",
        "    }",
        f"    const {r} moving = {f('fabs')}(sv);",
        "    /* adaptive_arm */",
        f"    {r} learned = {w.lit(0)}, norm2 = {w.lit(1)};",
        f"    for (int j = 0; j < {k}; ++j) {{",
        "        learned += s->theta[j] * phi[j];",
        "        norm2 += phi[j] * phi[j];",
        "    }",
    ]
    _ann_feedback(w, "f0 + s->payload_kg * f1 + learned", "GAMMA_PI * moving", "GAMMA_PE",
                  "P_MAX")
    w.step += [
        "    /* the weights: feedback-error learning, leakage, the projection onto the ball */",
        f"    const {r} adapting = {f('tanh')}({f('fabs')}(v_m) / ADAPT_SPEED);",
        f"    const {r} step = DT * GAMMA_TH * {f('pow')}(g, NOISE_EXP) * adapting / norm2 "
        "* (kp * e + BETA * moving * s->integral);",
        f"    const {r} leak = DT * LEAK;",
        f"    {r} dist2 = {w.lit(0)};",
        f"    for (int j = 0; j < {k}; ++j) {{",
        f"        {r} d = s->theta[j] - THETA0[j];",
        "        d = d + step * phi[j] - leak * d;",
        "        s->theta[j] = d;",
        "        dist2 += d * d;",
        "    }",
        f"    {r} scale = {w.lit(1)};",
        "    if (dist2 > RADIUS * RADIUS)",
        f"        scale = RADIUS / {f('sqrt')}(dist2);",
        f"    for (int j = 0; j < {k}; ++j)",
        "        s->theta[j] = THETA0[j] + scale * s->theta[j];",
    ]
    _clip_return(w)


def _emit_ctff(w: _Writer, c: ComputedTorque) -> None:
    """``controllers.ctff.ctff_arm`` (``ctff`` and ``ctff-adaptive``)."""
    _ctff_law(w, c)
    _clip_return(w)


def _ctff_law(w: _Writer, c: ComputedTorque, added=None) -> None:
    """``controllers.ctff.ctff_arm`` up to its clip: leaves ``u`` (V, before the clip),
    ``v_ff`` (its feedforward, the added voltage in it: the law's ``FF_VOLTS``), ``e``, ``kp``
    and, adaptive, ``g`` (the noise factor: ``NOISE_FACTOR``). ``added(w)``, where given,
    prints the voltage a composing law adds to the feedforward (the law's ``FF_ADDED``) from
    ``y_m``, ``v_m``, ``a``, ``dv_dp``, ``dv_dfc`` and returns its C name."""
    adaptive = isinstance(c, AdaptiveComputedTorque)
    m, r = c.model, w.real
    w.const("J0", m.inertia_kg_m2, "the model (controllers/ctff.py ArmModel): J(0), kg*m^2")
    w.const("JP", m.inertia_per_kg_m2, "dJ/dp, m^2")
    w.const("G0", m.gravity_nm, "G(0), N*m")
    w.const("GP", m.gravity_per_kg_nm, "dG/dp, N*m/kg")
    w.const("VISC", m.viscous_nm_s_per_rad, "b, N*m*s/rad")
    w.const("KT", m.torque_per_amp_nm_per_a, "N Kt, N*m/A")
    w.const("ETA", m.efficiency, "the gear's efficiency")
    w.const("RES", m.resistance_ohm, "R, ohm")
    w.const("IND", m.inductance_h, "L, H")
    w.const("KE", m.emf_v_s_per_rad, "Ke N, V*s/rad")
    w.const("FC_MODEL", m.coulomb_nm, "the model's Fc, N*m")
    w.const("P_MODEL", m.payload_kg, "the model's payload, kg")
    w.const("INV_FRICTION_SPEED", 1.0 / c.friction_speed_rad_s, f"1 / v_f, v_f = "
            f"{c.friction_speed_rad_s!r} rad/s")
    w.const("INV_GEAR_POWER", 1.0 / c.gear_power_w, f"1 / P_g, P_g = {c.gear_power_w!r} W")
    w.const("KP", c.kp, "proportional gain, V/rad" + (" (at no noise)" if adaptive else ""))
    w.const("KI", c.ki, "integral gain, V/(rad*s)" + (" (at no noise)" if adaptive else ""))
    if adaptive:
        w.const("P0", c.payload_kg, "the payload estimate's start, kg")
        w.const("FC0", m.coulomb_nm, "the Coulomb estimate's start (the model's Fc), N*m")
        w.const("P_MIN", c.payload_min_kg, "the payload estimate's bounds, kg")
        w.const("P_MAX", c.payload_max_kg)
        w.const("FC_MAX", c.coulomb_max_nm, "the Coulomb estimate's upper bound, N*m")
        w.const("GAMMA_I", c.gamma_i, "payload rate on the integrator, kg/(V^2*s)")
        w.const("GAMMA_E", c.gamma_e, "payload rate on the proportional term, kg/(V^2*s)")
        w.const("GAMMA_F", c.gamma_f, "friction rate, N*m/(V^2*s)")
        w.field(f"{r} payload_kg", "the payload estimate (kg)")
        w.field(f"{r} coulomb_nm", "the Coulomb friction estimate (N*m)")
        w.reset += ["    s->payload_kg = P0;", "    s->coulomb_nm = FC0;"]
        p, fc = "s->payload_kg", "s->coulomb_nm"
    else:
        w.const("P", c.payload_kg, "the model's payload, kg")
        w.const("FC", m.coulomb_nm, "Fc, N*m")
        p, fc = "P", "FC"
    _prefilter(w, c.prefilter, "the reference model", angle=True)
    w.field(f"{r} integral", "the integrator (V)")
    w.field(f"{r} current", "the feedforward's current at the last call (A)")
    w.field("int ff_started", "0 until the first call")
    w.step += [
        "    /* controllers/ctff.py ctff_arm */",
        f"    const {r} a = (CV0 * s->x0 + CV1 * s->x1 - v_m) / DT;",
        f"    {r} v_nom, dv_dp, dv_dfc, current, moving;",
        *("    " + line for line in _feedforward(w, p, fc, "y_m", "v_m", "a",
                                                 ["v_nom", "dv_dp", "dv_dfc", "current",
                                                  "moving"])),
        "    if (!s->ff_started) {",
        "        s->current = current;",
        "        s->ff_started = 1;",
        "    }",
    ]
    extra = "" if added is None else f" + {added(w)}"
    w.step += [
        f"    const {r} v_ff = v_nom + IND * (current - s->current) / DT{extra};",
        "    s->current = current;",
    ]
    if adaptive:
        ring = c.ring.ring0 is not None
        _noise_schedule(w, c.schedule.sigma0, c.ki_exponent, c.schedule.alpha,
                        c.noise_tau_s, "controllers/ctff.py NoiseSchedule",
                        (lambda w: _ring_schedule(w, c.ring, "y_err")) if ring else None)
    else:
        w.step.append("    (void)dv_dp, (void)dv_dfc, (void)moving;  /* ctff: no estimates */")
        w.step.append(f"    const {r} kp = KP, ki = KI;")
    w.step += [
        "    /* controllers/ctff.py ctff_arm: the PI on the model's error */",
        f"    const {r} e = y_err;",
        f"    {r} u;",
        *("    " + line for line in inline(w, pid_law.model_pi, [
            "s->integral", "e", "kp", "ki", "DT", "VMAX", "v_ff"], ["u", "s->integral"])),
    ]
    if adaptive:
        w.step += [
            "    /* ctff_arm: the projected gradient laws */",
            f"    const {r} pv = kp * e;",
            f"    const {r} p = s->payload_kg + DT * dv_dp * (GAMMA_I * moving * s->integral "
            "+ GAMMA_E * pv);",
            "    s->payload_kg = p < P_MIN ? P_MIN : (p > P_MAX ? P_MAX : p);",
            f"    const {r} fc = s->coulomb_nm + DT * GAMMA_F * dv_dfc * (s->integral + pv);",
            f"    s->coulomb_nm = fc < {w.lit(0)} ? {w.lit(0)} : (fc > FC_MAX ? FC_MAX : fc);",
        ]


# ArmModel.vector()'s numbers as the C constants _ctff_law declares (controllers.ctff M_*)
_MODEL_CONSTANTS = ("J0", "JP", "G0", "GP", "VISC", "FC_MODEL", "KT", "ETA", "RES", "IND", "KE",
                    "P_MODEL")


def _feedforward(w: _Writer, payload: str, coulomb: str, q: str, v: str, a: str,
                 outs: Sequence[str]) -> list[str]:
    """``controllers.ctff.feedforward_of`` printed from its source on the model's constants
    (:data:`_MODEL_CONSTANTS`): (V without L di/dt, dV/dp, dV/dFc, i, |sgn v|) into ``outs``."""
    return inline(w, ctff.feedforward_of, [
        _MODEL_CONSTANTS, payload, coulomb, q, v, a, "INV_FRICTION_SPEED", "INV_GEAR_POWER"],
        outs)


def _nf_features(w: _Writer, c: NeuralFlyController) -> int:
    """``controllers.neural_fly.policy.Features.at`` (with ``inputs_of``) as the helper
    ``features(q, v, acc, dv_dp, dv_dfc, phi)``; returns K, the basis's size."""
    r, f = w.real, w.fn
    layers = c.features.layers
    w.const("NF_VELOCITY_SCALE", nf_policy.VELOCITY_SCALE_RAD_S, "the inputs' velocity scale, "
            "rad/s (controllers/neural_fly/policy.py inputs_of)")
    w.const("NF_ACCELERATION_SCALE", nf_policy.ACCELERATION_SCALE_RAD_S2,
            "their acceleration scale, rad/s^2")
    w.const("NF_SIGN_SPEED", nf_policy.SIGN_SPEED_RAD_S, "their smooth sign's width, rad/s")
    for j, (wj, bj) in enumerate(layers):
        w.array(f"NF_W{j}", wj, f"feature layer {j}: W {wj.shape} (spectral normalisation "
                f"folded in; the checkpoint's W{j}, Features.layers[{j}])")
        w.array(f"NF_B{j}", bj, f"its bias b{j}")
    k = c.features.size
    n_in = nf_policy.N_INPUTS
    lines = [
        "/* controllers/neural_fly/policy.py Features.at: phi = (the network of inputs_of(q, v,",
        "   acc), dV/dp, dV/dFc, 1); tanh on every layer but the last */",
        f"static void features({r} q, {r} v, {r} acc, {r} dv_dp, {r} dv_dfc, {r} phi[{k}])",
        "{",
        f"    const {r} h0[{n_in}] = {{{f('sin')}(q), {f('cos')}(q), v / NF_VELOCITY_SCALE, "
        f"acc / NF_ACCELERATION_SCALE, {f('tanh')}(v / NF_SIGN_SPEED)}};",
    ]
    for j, (wj, _) in enumerate(layers):
        n, m = wj.shape
        last = j == len(layers) - 1
        out = "phi" if last else f"h{j + 1}"
        if not last:
            lines.append(f"    {r} {out}[{m}];")
        lines += [
            f"    for (int k = 0; k < {m}; ++k) {{",
            f"        {r} z = h{j}[0] * NF_W{j}[0][k];",
            f"        for (int i = 1; i < {n}; ++i)",
            f"            z += h{j}[i] * NF_W{j}[i][k];",
            f"        {out}[k] = " + (f"z + NF_B{j}[k];" if last else
                                     f"{f('tanh')}(z + NF_B{j}[k]);"),
            "    }",
        ]
    m = layers[-1][0].shape[1]
    lines += [f"    phi[{m}] = dv_dp;", f"    phi[{m + 1}] = dv_dfc;",
              f"    phi[{m + 2}] = {w.lit(1)};", "}"]
    w.helpers.append("\n".join(lines))
    return k


def _emit_neural_fly(w: _Writer, c: NeuralFlyController) -> None:
    """``controllers.neural_fly.policy.NeuralFlyController``: ``ctff-adaptive``'s law
    (:func:`_ctff_law`) with phi(x_m) . a as its added feedforward, then (adapt) the state
    filters and the composite law (``_composite``)."""
    r, f, law = w.real, w.fn, c.law
    k = _nf_features(w, c)
    w.array("NF_A0", c.a0, f"a0, the prior coefficients ({k},) (the checkpoint's a0)")
    w.field(f"{r} coef[{k}]", "a, the coefficients")
    w.reset.append(f"    for (int j = 0; j < {k}; ++j) s->coef[j] = NF_A0[j];")

    def added(w: _Writer) -> str:
        w.step += [
            "    /* controllers/neural_fly/policy.py NeuralFlyController.compute: the features at",
            "       the model's state, phi_m . a added to the feedforward (ctff's FF_ADDED) */",
            f"    {r} phi_m[{k}];",
            "    features(y_m, v_m, a, dv_dp, dv_dfc, phi_m);",
            f"    {r} ff_added = {w.lit(0)};",
            f"    for (int j = 0; j < {k}; ++j)",
            "        ff_added += phi_m[j] * s->coef[j];",
        ]
        return "ff_added"

    _ctff_law(w, c, added)
    if not c.adapt:
        _clip_return(w)
        return
    fl = c.filter
    for name, value in zip(("NF_AD00", "NF_AD01", "NF_AD10", "NF_AD11"), fl.ad.ravel(),
                           strict=True):
        w.const(name, value, "" if name != "NF_AD00" else
                f"the state filter w^2 / (s^2 + 2 w s + w^2), {law['filter_hz']!r} Hz, at "
                f"the control period: exp(A h) (StateFilter.ad), then its input column")
    w.const("NF_BD0", fl.bd[0], "StateFilter.bd[0]")
    w.const("NF_BD1", fl.bd[1], "StateFilter.bd[1]")
    w.const("NF_LEAK", law["leak_per_s"], "lambda, the leakage to a0 (and P's), 1/s")
    w.const("NF_Q", law["q_per_s"], "Q = q I, the gain matrix's growth, 1/s")
    w.const("NF_R0", law["r0_v2_s"], "R0: the prediction error's weight is 1 / R0, V^2*s")
    w.const("NF_P0", law["p0"], "P's start, p0 I")
    w.const("NF_TRACK", law["tracking_gain"], "k_s, the tracking term's weight, 1/V")
    w.const("NF_NOISE_EXP", law["noise_exponent"], "m: the tracking term falls as g^m")
    w.const("NF_RADIUS", law["radius"], "rho, the projection's radius around a0")
    w.const("NF_ADAPT_SPEED", law["adapt_speed_rad_s"], "v_a, the speed gates' width, rad/s")
    w.const("NF_TINY", 1e-300, "the projection's floor on |a - a0|")
    w.field(f"{r} gain[{k}][{k}]", "P, the gain matrix (symmetric)")
    w.field(f"{r} xq, xv", "the measured angle's state filter: (q_f, q_f')")
    w.field(f"{r} uq, uv", "the voltage's state filter: (u_f, u_f')")
    w.field(f"{r} u_last", "the voltage of the last call (V)")
    w.field("int nf_started", "0 until the first call (the filters start at rest there)")
    w.reset.append(f"    for (int i = 0; i < {k}; ++i) s->gain[i][i] = NF_P0;")
    w.step += [
        "    const " + r + " u_out = u < -VMAX ? -VMAX : (u > VMAX ? VMAX : u);",
        "    /* compute: the measured state and the voltage that acted since the last sample,",
        "       filtered alike (StateFilter.step: at rest at the first sample) */",
        "    if (!s->nf_started) {",
        "        s->xq = measured_rad;",
        "        s->uq = u_out;",
        "        s->u_last = u_out;",
        "        s->nf_started = 1;",
        "    }",
        f"    const {r} xq0 = s->xq, xv0 = s->xv;",
        "    s->xq = NF_AD00 * xq0 + NF_AD01 * xv0 + NF_BD0 * measured_rad;",
        "    s->xv = NF_AD10 * xq0 + NF_AD11 * xv0 + NF_BD1 * measured_rad;",
        f"    const {r} q_f = s->xq, v_f = s->xv, a_f = (v_f - xv0) / DT;",
        f"    const {r} uq0 = s->uq, uv0 = s->uv;",
        "    s->uq = NF_AD00 * uq0 + NF_AD01 * uv0 + NF_BD0 * s->u_last;",
        "    s->uv = NF_AD10 * uq0 + NF_AD11 * uv0 + NF_BD1 * s->u_last;",
        "    s->u_last = u_out;",
        "    /* the measured residual: the filtered voltage less the model's at the filtered",
        "       state (at the estimates after this sample's update) */",
        f"    {r} v_nom_f, dv_dp_f, dv_dfc_f, current_f, moving_f;",
        *("    " + line for line in _feedforward(
            w, "s->payload_kg", "s->coulomb_nm", "q_f", "v_f", "a_f",
            ["v_nom_f", "dv_dp_f", "dv_dfc_f", "current_f", "moving_f"])),
        "    (void)current_f, (void)moving_f;",
        f"    const {r} residual = s->uq - v_nom_f;",
        f"    const {r} gate_f = {f('tanh')}({f('fabs')}(v_f) / NF_ADAPT_SPEED);",
        f"    const {r} gate_m = {f('tanh')}({f('fabs')}(v_m) / NF_ADAPT_SPEED);",
        f"    {r} phi[{k}];",
        "    features(q_f, v_f, a_f, dv_dp_f, dv_dfc_f, phi);",
        "    /* NeuralFlyController._composite: P's growth and leakage, the prediction error's",
        "       rank-one step, the tracking term on phi_m, the leakage, the projection */",
        f"    const {r} keep = {w.lit(1)} - {w.lit(2)} * NF_LEAK * DT, grow = DT * NF_Q;",
        f"    for (int i = 0; i < {k}; ++i) {{",
        f"        for (int j = 0; j < {k}; ++j)",
        "            s->gain[i][j] = s->gain[i][j] * keep;",
        "        s->gain[i][i] = s->gain[i][i] + grow;",
        "    }",
        f"    const {r} rate = gate_f * g * g / NF_R0;",
        f"    {r} p_phi[{k}], p_phi_m[{k}], quad = {w.lit(0)}, pred = {w.lit(0)};",
        f"    for (int i = 0; i < {k}; ++i) {{",
        "        p_phi[i] = s->gain[i][0] * phi[0];",
        "        p_phi_m[i] = s->gain[i][0] * phi_m[0];",
        f"        for (int j = 1; j < {k}; ++j) {{",
        "            p_phi[i] += s->gain[i][j] * phi[j];",
        "            p_phi_m[i] += s->gain[i][j] * phi_m[j];",
        "        }",
        "    }",
        f"    for (int i = 0; i < {k}; ++i) {{",
        "        quad += phi[i] * p_phi[i];",
        "        pred += phi[i] * s->coef[i];",
        "    }",
        f"    const {r} denom = {w.lit(1)} + DT * rate * quad;",
        f"    const {r} step = DT * rate * (pred - residual) / denom;",
        f"    const {r} track = DT * NF_TRACK * {f('pow')}(g, NF_NOISE_EXP) * gate_m * "
        "(u_out - v_ff);",
        f"    const {r} leak = DT * NF_LEAK;",
        f"    for (int i = 0; i < {k}; ++i) {{",
        f"        {r} ai = s->coef[i] - step * p_phi[i];",
        "        ai = ai + track * p_phi_m[i];",
        "        s->coef[i] = ai - leak * (ai - NF_A0[i]);",
        "    }",
        f"    const {r} shrink = DT * rate / denom;",
        f"    for (int i = 0; i < {k}; ++i)",
        f"        for (int j = i; j < {k}; ++j) {{",
        f"            const {r} pij = s->gain[i][j] - shrink * p_phi[i] * p_phi[j];",
        f"            const {r} pji = s->gain[j][i] - shrink * p_phi[j] * p_phi[i];",
        f"            s->gain[i][j] = s->gain[j][i] = {w.lit(0.5)} * (pij + pji);",
        "        }",
        f"    {r} dist2 = {w.lit(0)};",
        f"    for (int i = 0; i < {k}; ++i) {{",
        f"        const {r} d = s->coef[i] - NF_A0[i];",
        "        dist2 += d * d;",
        "    }",
        f"    const {r} dist = {f('sqrt')}(dist2);",
        f"    {r} scale = NF_RADIUS / (dist > NF_TINY ? dist : NF_TINY);",
        f"    scale = scale < {w.lit(1)} ? scale : {w.lit(1)};",
        f"    for (int i = 0; i < {k}; ++i)",
        "        s->coef[i] = NF_A0[i] + (s->coef[i] - NF_A0[i]) * scale;",
        "    return u_out;",
    ]


def _emit_ann_mrc(w: _Writer, c: NeuralModelReferenceController, ratio: int) -> None:
    nr, ny, nu = c.nr, c.ny, c.nu
    n, h = nr + ny + nu, c.hidden
    r, f = w.real, w.fn
    w.array("W1", c.w1, f"the hidden layer on the raw delays ({h}, {n}), the input scaling "
            f"folded in (controllers/ann_mrc/checkpoint.py: w1 @ input_matrix; "
            f"NeuralModelReferenceController.w1)")
    w.array("B1", c.b1, "its bias (NeuralModelReferenceController.b1)")
    w.array("W2", c.w2, "the output weights (NeuralModelReferenceController.w2)")
    w.const("B2", c.b2, "the output bias (NeuralModelReferenceController.b2)")
    w.const("SUPPLY", c.supply_voltage_v, "the supply the network's tanh output is scaled "
            "to, V (NeuralModelReferenceController.supply_voltage_v)")
    act = (f"{w.lit(0.5)} * ({w.lit(1)} + {f('tanh')}({w.lit(0.5)} * z))"
           if c.activation == "sigmoid" else f"{f('tanh')}(z)")
    w.field(f"{r} x[{n}]", f"the delays: r[k..k-{nr - 1}], y[k..k-{ny - 1}], "
            f"u[k-1..k-{nu}], newest first")
    w.field(f"{r} held", "the voltage held between samples (V)")
    w.field("int countdown", "calls left before the next sample")
    w.field("int started", "0 until the first sample")
    w.helpers.append("\n".join([
        f"/* controllers/ann_mrc/policy.py NeuralModelReferenceController.network ({c.activation} "
        "hidden layer) */",
        f"static {r} network(const {r} x[{n}])",
        "{",
        f"    {r} out = {w.lit(0)};",
        f"    for (int k = 0; k < {h}; ++k) {{",
        f"        {r} z = x[0] * W1[k][0];",
        f"        for (int j = 1; j < {n}; ++j)",
        "            z += x[j] * W1[k][j];",
        "        z += B1[k];",
        f"        out += {act} * W2[k];",
        "    }",
        f"    return SUPPLY * {f('tanh')}(out + B2);",
        "}",
    ]))
    step = [
        "    /* controllers/ann_mrc/policy.py NeuralModelReferenceController.compute: a new",
        f"       voltage every {ratio} calls (its sample time), the first call included; held in",
        "       between */",
        "    if (s->countdown > 0) {",
        "        s->countdown -= 1;",
        "        return s->held;",
        "    }",
        "    s->countdown = SAMPLE_CALLS - 1;",
        "    if (!s->started) {  /* at rest before the first sample */",
        f"        for (int i = 0; i < {nr}; ++i) s->x[i] = reference_rad;",
        f"        for (int i = {nr}; i < {nr + ny}; ++i) s->x[i] = measured_rad;",
        "        s->started = 1;",
        "    } else {",
        f"        for (int i = {nr - 1}; i > 0; --i) s->x[i] = s->x[i - 1];",
        "        s->x[0] = reference_rad;",
        f"        for (int i = {nr + ny - 1}; i > {nr}; --i) s->x[i] = s->x[i - 1];",
        f"        s->x[{nr}] = measured_rad;",
        "    }",
        f"    {r} u = network(s->x);",
        "    u = u < -VMAX ? -VMAX : (u > VMAX ? VMAX : u);",
    ]
    if nu > 1:
        step.append(f"    for (int i = {n - 1}; i > {nr + ny}; --i) s->x[i] = s->x[i - 1];")
    if nu:
        step.append(f"    s->x[{nr + ny}] = u;")
    step += ["    s->held = u;", "    return u;"]
    w.step += step


def _call_ratio(c: NeuralModelReferenceController, call_period_s: float) -> int:
    """How many calls per sample of ann-mrc (the check of ``controllers.ann.from_checkpoint``)."""
    ratio = c.sample_time_s / call_period_s
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) * call_period_s > SAMPLE_EPS_S:
        raise ValueError(f"the call period {call_period_s:g} s does not divide the network's "
                         f"sample time {c.sample_time_s:g} s")
    return round(ratio)


def source_lines(controller) -> list[str]:
    """Where the numbers come from: the controller's checkpoint and its weights' SHA-256."""
    info = getattr(controller, "info", {}) or {}
    lines = []
    if "checkpoint" in info:
        lines.append(f"checkpoint {info['checkpoint']}")
        sha = (info.get("checkpoint_meta") or {}).get("weights_sha256")
        if sha:
            lines.append(f"  weights sha256 {sha}")
    return lines


def generate(controller, precision: str = "float32", *, call_period_s: float | None = None,
             provenance: Sequence[str] | None = None) -> CCode:
    """The C99 header and source of a built one-arm controller.

    Args:
        controller: a :class:`~controllers.pid.PID`, :class:`~controllers.pid2dof.PID2DOF`,
            :class:`~controllers.ctff.ComputedTorque` (``ctff``),
            :class:`~controllers.ctff.AdaptiveComputedTorque` (``ctff-adaptive``),
            :class:`~controllers.ann.policy.NeuralFeedforwardController` (``ann``),
            :class:`~controllers.ann_adaptive.policy.AdaptiveNeuralController`
            (``ann-adaptive``),
            :class:`~controllers.ann_mrc.policy.NeuralModelReferenceController` (``ann-mrc``) or
            :class:`~controllers.neural_fly.policy.NeuralFlyController` (``neural-fly``),
            exactly these classes (a subclass may change the law).
        precision: ``float32`` or ``float64`` (``NAME_real``).
        call_period_s: how often ``NAME_step`` is called (s). Default: the controller's
            ``dt_s``; for ann-mrc any divisor of its sample time (it holds its voltage in
            between, as the Python one does); for the others it must be their ``dt_s``.
        provenance: the header comment's lines on where the numbers come from (a gains
            file or checkpoint and its SHA-256); None: :func:`source_lines`.

    Raises:
        UserError: a controller of another kind (:func:`not_exportable`), a constant this
            precision cannot hold, a law its form cannot hold.
        ValueError: a bad precision or call period, a controller of several arms.
    """
    kinds = {PID: "pid", PID2DOF: "pid2dof", NeuralFeedforwardController: "ann",
             NeuralModelReferenceController: "ann-mrc", AdaptiveNeuralController: "ann-adaptive",
             ComputedTorque: "ctff", AdaptiveComputedTorque: "ctff-adaptive",
             NeuralFlyController: "neural-fly"}
    kind = kinds.get(type(controller))
    if kind is None:
        raise not_exportable(getattr(controller, "name", type(controller).__name__))
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if getattr(controller, "n_arms", 1) != 1:
        raise ValueError("export a controller built for one arm (n_arms = 1)")
    dt = float(controller.dt_s)
    period = dt if call_period_s is None else float(call_period_s)
    if kind == "ann-mrc":
        ratio = _call_ratio(controller, period)
    elif abs(period - dt) > 1e-12:
        raise ValueError(f"{kind} runs at its dt_s {dt:g} s; it cannot be called every "
                         f"{period:g} s")
    name = kind.replace("-", "_")
    w = _Writer(name, precision)
    w.const("DT", dt, "the law's sample time, s (dt_s)")
    w.const("VMAX", controller.voltage_limit_v, "output saturation +-VMAX, V (voltage_limit_v)")
    emitters = {"pid": _emit_pid, "pid2dof": _emit_pid2dof, "ann": _emit_ann,
                "ann-adaptive": _emit_ann_adaptive, "ctff": _emit_ctff,
                "ctff-adaptive": _emit_ctff, "neural-fly": _emit_neural_fly,
                "ann-mrc": lambda w, c: _emit_ann_mrc(w, c, ratio)}
    try:
        emitters[kind](w, controller)
    except UserError:
        raise
    except ValueError as exc:  # a law this form cannot hold (a float32 prefilter off its rest)
        raise UserError(f"{kind} cannot be exported in {precision}: {exc}") from None
    sources = source_lines(controller) if provenance is None else list(provenance)
    return _files(w, kind, controller, period, sources,
                  ratio if kind == "ann-mrc" else 1)


def _files(w: _Writer, kind: str, controller, period: float, sources: list[str],
           ratio: int) -> CCode:
    name, real = w.name, w.real
    ctype = "float" if w.f32 else "double"
    guard = f"{name.upper()}_H"
    sample = float(getattr(controller, "sample_time_s", controller.dt_s))
    doc = [
        f"{name}.h: armsim's `{kind}` controller ({comment(type(controller).__module__)}."
        f"{comment(type(controller).__name__)})",
        "as C99, generated by controllers/codegen.py.",
        "Do not edit: regenerate with python scripts/export_controller.py.",
        *(comment(f"Source: {s}" if not s.startswith(" ") else s) for s in sources),
        "",
        f"Precision: {'float32' if w.f32 else 'float64'}: {real} is {ctype}, so "
        f"{name}_step takes and returns {ctype}.",
        "Units: reference_rad and measured_rad in rad (the joint angle, 0 hanging down);",
        f"the result in V, within +-{controller.voltage_limit_v:g} V (the supply).",
        f"Call {name}_reset once, then {name}_step every {period!r} s "
        f"({name.upper()}_CALL_PERIOD_S),",
        "for example from a timer interrupt; write the volts to the H-bridge as duty =",
        "V / supply. No heap, no globals: one state per motor.",
    ]
    if kind == "ann-mrc":
        doc += [f"The network samples every {sample!r} s ({ratio} calls, the first call "
                f"included)", "and holds its voltage in between, as the Python one does."]
    macros = [
        f"#define {name.upper()}_CALL_PERIOD_S {period!r}",
        f"#define {name.upper()}_SAMPLE_TIME_S {sample!r}",
        f"#define {name.upper()}_VOLTAGE_LIMIT_V {float(controller.voltage_limit_v)!r}",
    ]
    header = "\n".join([
        "/*", *(f" * {line}".rstrip() for line in doc), " */",
        f"#ifndef {guard}", f"#define {guard}", "",
        f"typedef {ctype} {real};", "", *macros, "",
        "typedef struct {", *w.fields, f"}} {name}_state;", "",
        "/* Forget all internal state (integrators, filters, delays). */",
        f"void {name}_reset({name}_state *s);", "",
        "/* The armature voltage (V) for this call. */",
        f"{real} {name}_step({name}_state *s, {real} reference_rad, {real} measured_rad);", "",
        f"#endif /* {guard} */", ""])
    code = "\n".join([*w.helpers, *w.reset, *w.step])
    # the constants this form uses (the float32 prefilter needs no B, a law without
    # feedforward no acceleration)
    used = [(text, n) for cname, text, n in w.consts if re.search(rf"\b{cname}\b", code)]
    consts = [text for text, _ in used]
    if kind == "ann-mrc":
        consts.insert(0, f"#define SAMPLE_CALLS {ratio}  /* calls per network sample */")
    source = "\n".join([
        f"/* {name}.c: generated by controllers/codegen.py from armsim's `{kind}` controller;",
        " * see " + f"{name}.h. Every constant is the Python object's, printed exactly. */",
        f'#include "{name}.h"', "", "#include <math.h>", "",
        *consts, "",
        *(h + "\n" for h in w.helpers),
        f"void {name}_reset({name}_state *s)", "{",
        f"    *s = ({name}_state){{0}};", *w.reset, "}", "",
        f"{real} {name}_step({name}_state *s, {real} reference_rad, {real} measured_rad)", "{",
        *w.step, "}", ""])
    return CCode(name, kind, "float32" if w.f32 else "float64", header, source, period,
                 sample, sum(n for _, n in used))
