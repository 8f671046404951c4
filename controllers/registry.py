"""Controllers by the names users type, as Gymnasium's ``make`` finds environments.

A controller choice is one of:

* a registered name (``pid``, ``ann``, ``ann-mrc``, ...);
* a gains file: a shipped name (``pid2dof-tuned`` for ``controllers/gains/pid2dof-tuned.json``)
  or a path ``*.json`` written by ``armsim tune`` (its controller with its options, labelled
  by the file's ``name``);
* ``c:NAME`` or ``c:GAINS``: the controller exported to C and compiled
  (``controllers.cloop``; ``NAME`` one of ``controllers.codegen.EXPORTABLE``), with
  ``NAME``'s options and ``precision`` (float32 or float64);
* an entry point ``"package.module:Attr"`` or ``"path/to/file.py:Attr"``, ``Attr`` a
  Controller class or a factory function; other packages register theirs under the Python
  entry-point group ``armsim.controllers``.

A controller is built with keyword arguments ``Attr(dt_s=..., voltage_limit_v=..., [n_arms=N,]
**options)``; ``options`` are checked against its signature before anything runs. An entry
point that accepts ``n_arms`` is vectorised (one object drives N arms with (N,) arrays); any
other gets one copy per arm (:class:`PerArm`).

A gains file is JSON ``{"format": "armsim-gains/1", "name", "controller", "options", ...}``:
only ``controller`` and ``options`` (and ``name``, the label) matter to a run; the rest says
how a tuner found them (``armsim.training.tuning``), and rerunning its ``command`` rewrites it
byte for byte on the same software.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import inspect
import json
import math
import sys
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armsim.config import COMPILED_PREFIX, refuse_code
from armsim.errors import UserError, short
from armsim.io import read_json

ENTRY_POINT_GROUP = "armsim.controllers"
GAINS_FORMAT = "armsim-gains/1"
GAINS_DIR = Path(__file__).resolve().parent / "gains"
_RESERVED = ("dt_s", "voltage_limit_v", "n_arms")
COMPILED_FACTORIES = "controllers.cloop:COMPILED"


class RegistryError(UserError):
    """An unknown controller, an entry point that cannot be loaded, a bad gains file or a bad
    option."""


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: the name users type, the entry point ``"module:Attr"`` of its
    class or factory, a summary for ``--help``, and the ``"format"`` of the checkpoints it
    reads (its ``checkpoint`` option), so that a comparison's ``--checkpoint`` goes only to
    the controllers that read it."""

    name: str
    entry_point: str
    summary: str = ""
    checkpoint_format: str | None = None


_REGISTRY: dict[str, ControllerSpec] = {}


def register(name: str, entry_point: str, summary: str = "",
             checkpoint_format: str | None = None) -> ControllerSpec:
    """Register (or replace) a controller under ``name``."""
    if not name or ":" in name or name != name.strip():
        raise RegistryError(f"a controller name must be a plain word, got {name!r}")
    _REGISTRY[name] = ControllerSpec(name, entry_point, summary, checkpoint_format)
    return _REGISTRY[name]


register("pid", "controllers.pid:PID",
         "PID on the measured angle, the study's gains P=25 I=17 D=11 by default")
register("voltage", "controllers.voltage:OpenLoopVoltage",
         "open-loop voltage: a constant (--voltage V) or a profile")
register("pid2dof", "controllers.pid2dof:PID2DOF",
         "2-DOF PID: the reference model filters the setpoint, a PID follows it "
         "(study gains by default; tuned: pid2dof-tuned)")
register("ann", "controllers.ann:from_checkpoint",
         "neural inverse-dynamics feedforward (linear in an online payload estimate) with a "
         "noise-scheduled PI on the reference model's error",
         checkpoint_format="armsim-ann-ff-controller")
register("ann-adaptive", "controllers.ann_adaptive:from_checkpoint",
         "ann with its network's hidden layer as a basis whose output weights adapt online "
         "(feedback-error learning, leakage, projection); adapt=false: ann's law",
         checkpoint_format="armsim-ann-adaptive-controller")
register("ann-structural", "controllers.ann.structural:from_checkpoint",
         "ann with its scalars tuned on the training structures under a margin (Ms <= 2)")
register("ann-adaptive-structural", "controllers.ann_adaptive.structural:from_checkpoint",
         "ann-adaptive on ann-structural, its rates tuned on the training structures under a "
         "margin (Ms <= 2)")
# registered forms whose law is another's, read from their own checkpoints (analyze linearises
# and export prints them as that law)
LAW_OF = {"ann-structural": "ann", "ann-adaptive-structural": "ann-adaptive"}
register("neural-fly", "controllers.neural_fly:from_checkpoint",
         "Neural-Fly: ctff-adaptive's feedback, the datasheet model plus a residual on "
         "features meta-learned across training plants (DAIML), its last layer adapted by the "
         "composite law (gain matrix P); adapt=false: the prior alone",
         checkpoint_format="armsim-neural-fly-controller")
register("ann-mrc", "controllers.ann_mrc:from_checkpoint",
         "the study's neural model-reference controller (NARX plant model + BPTT), kept as "
         "the study made it", checkpoint_format="armsim-ann-controller")
register("rl", "controllers.rl:from_policy",
         "a PPO policy trained by reward on armsim/ArmPosition-v0 (compiled inference, 20 ms)")
register("rl-structural", "controllers.rl:from_structural_policy",
         "rl trained with each arm of the vector env on one of the training structures "
         "(flexible joints at 7 and 32 Hz, 0.2 mrad free play, 3 ms delay, rigid)")
register("ctff", "controllers.ctff:ComputedTorque",
         "computed-torque feedforward from the datasheet model (inertia, gravity, friction, "
         "4-quadrant gear, winding) with a 2-DOF PI on the reference model's error")
register("ctff-adaptive", "controllers.ctff:AdaptiveComputedTorque",
         "ctff with online payload and friction estimates (projected gradient laws) and the "
         "noise-scheduled PI gains ann uses")
register("cascade", "controllers.cascade:CascadePP",
         "the EMPS rig's cascaded law: a P position loop around a P velocity loop "
         "(docs/emps.md)")


_BUILTIN = tuple(_REGISTRY)  # the project's own, before any plug-in


def _plugins() -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _REGISTRY.setdefault(ep.name, ControllerSpec(ep.name, ep.value, "plug-in"))


_plugins()


def names() -> list[str]:
    """Registered controller names."""
    return list(_REGISTRY)


def shipped() -> list[str]:
    """The names the project ships, in a fixed order: its controllers, then its gains files
    (plug-ins excluded; ``armsim.plots`` gives name k style k)."""
    return list(_BUILTIN) + list(shipped_gains())


def shipped_gains() -> dict[str, Path]:
    """Name -> path of every shipped gains file."""
    return {p.stem: p for p in sorted(GAINS_DIR.glob("*.json"))}


def choices() -> list[str]:
    """Every name a user may type: registered controllers and shipped gains files."""
    return names() + list(shipped_gains())


def did_you_mean(text: str, options: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``options``, or nothing."""
    close = difflib.get_close_matches(text, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def spec(name: str) -> ControllerSpec:
    """The spec of a registered name, or an ad-hoc one for an entry point ``"x:Attr"``."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name.startswith(COMPILED_PREFIX):
        return _compiled_spec(name)
    if ":" in name:
        return ControllerSpec(name, name, "plug-in")
    raise RegistryError(f"unknown controller {name!r}{did_you_mean(name, choices())}; "
                        f"registered: {', '.join(names())}; shipped gains: "
                        f"{', '.join(shipped_gains())}; or an entry point "
                        f"'package.module:Class' or 'file.py:Class'")


def exportable() -> tuple[str, ...]:
    """The names ``c:`` and export take: the exportable laws (``controllers.codegen``) and the
    registered forms of them read from their own checkpoints (:data:`LAW_OF`)."""
    from controllers import codegen

    return codegen.EXPORTABLE + tuple(n for n, law in LAW_OF.items()
                                      if law in codegen.EXPORTABLE)


def _compiled_spec(name: str) -> ControllerSpec:
    from controllers import codegen

    source = name[len(COMPILED_PREFIX):]
    if source not in exportable():
        raise codegen.not_exportable(source)
    return ControllerSpec(name, f"{COMPILED_FACTORIES}.{source.replace('-', '_')}",
                          f"{source} exported to C and compiled (option precision: float32 "
                          f"or float64)", checkpoint_format=spec(source).checkpoint_format)


# -- what a user can type ------------------------------------------------------------------
ROOT = Path(__file__).resolve().parent.parent


def _shown(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def default_artifact(name: str) -> Path | None:
    """The checkpoint or policy a registered controller reads by default: its package's
    ``DEFAULT_CHECKPOINT`` or ``DEFAULT_POLICY`` (None for a law without one)."""
    module = importlib.import_module(spec(name).entry_point.partition(":")[0])
    return getattr(module, "DEFAULT_CHECKPOINT", None) or getattr(module, "DEFAULT_POLICY", None)


def _made_by(path: Path | None) -> str:
    if path is None:
        return ""
    data = read_json(path, RegistryError, what="artifact")
    return data.get("command", "") if isinstance(data, dict) else ""


def catalogue() -> list[dict]:
    """One row per name a user can type: ``name``, ``family`` (the registered controller it
    builds), ``artifact`` (its gains file, checkpoint or policy; for ``c:`` names the C it
    generates), ``made_by`` (the command recorded in that artifact) and ``exportable`` (whether
    ``c:NAME`` and ``armsim export`` take it)."""
    from controllers import codegen

    rows = []
    for name in names():
        path = None if spec(name).summary == "plug-in" else default_artifact(name)
        rows.append({"name": name, "family": name if name in _BUILTIN else "plug-in",
                     "artifact": _shown(path) if path else "", "made_by": _made_by(path),
                     "exportable": name in exportable()})
    for name, path in shipped_gains().items():
        g = read_gains(path)
        command = g.data.get("command", "")
        rows.append({"name": name, "family": g.controller, "artifact": _shown(path),
                     "made_by": f"{command} --out {_shown(path)} --overwrite" if command
                     and "--out" not in command else command,
                     "exportable": g.controller in codegen.EXPORTABLE})
    for row in list(rows):
        if row["exportable"]:
            rows.append({"name": COMPILED_PREFIX + row["name"], "family": row["family"],
                         "artifact": f"C generated from {row['name']}, compiled on first use",
                         "made_by": "", "exportable": True})
    return rows


# -- gains files --------------------------------------------------------------------------
@dataclass(frozen=True)
class Gains:
    """A gains file's controller, options and label (``data``: the whole file)."""

    name: str
    controller: str
    options: dict
    path: Path
    data: dict = field(repr=False, default_factory=dict)


def gains_path(text: str) -> Path | None:
    """The gains file a choice names (a shipped name or a ``.json`` path), else None."""
    if text in _REGISTRY or ":" in text:
        return None
    if text in shipped_gains():
        return shipped_gains()[text]
    return Path(text) if text.lower().endswith(".json") else None


def read_gains(path: Path | str) -> Gains:
    """Read and check a gains file: its controller registered, its options valid for it.

    Raises:
        RegistryError: not found, not JSON, not a gains file, or a bad controller or option
            (one line naming the file).
    """
    path = Path(path)
    data = read_json(path, RegistryError, what="gains file")
    if not (isinstance(data, dict) and data.get("format") == GAINS_FORMAT):
        raise RegistryError(f"{path}: not a gains file (no \"format\": \"{GAINS_FORMAT}\"); "
                            f"write one with `armsim tune`")
    controller, options = data.get("controller"), data.get("options")
    if not isinstance(controller, str) or not isinstance(options, dict):
        raise RegistryError(f"{path}: a gains file needs \"controller\" (a name) and "
                            f"\"options\" (an object)")
    try:
        refuse_code(controller, "its \"controller\"")
        check_options(controller, options)
    except UserError as exc:
        raise RegistryError(f"{path}: {exc}") from None
    name = data.get("name") if isinstance(data.get("name"), str) else path.stem
    return Gains(name, controller, dict(options), path, data)


def write_gains(path: Path | str, data: dict) -> None:
    """Write a gains file atomically (keys in the given order, floats exactly)."""
    from armsim.io import atomic_write_text

    for k, v in data.get("options", {}).items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"option {k} is not finite: {v}")
    atomic_write_text(path, json.dumps({"format": GAINS_FORMAT, **data}, indent=2) + "\n")


@dataclass(frozen=True)
class Choice:
    """A controller choice resolved: the label tables use, the controller, its options and,
    for a gains file, the file."""

    label: str
    controller: str
    options: dict
    gains: Gains | None = None


def choice(text: str) -> Choice:
    """Resolve a controller choice (module docstring); raises RegistryError."""
    if text.startswith(COMPILED_PREFIX) and gains_path(text[len(COMPILED_PREFIX):]):
        c = choice(text[len(COMPILED_PREFIX):])
        spec(COMPILED_PREFIX + c.controller)
        return Choice(text, COMPILED_PREFIX + c.controller, c.options, c.gains)
    path = gains_path(text)
    if path is not None:
        g = read_gains(path)
        return Choice(g.name, g.controller, g.options, g)
    spec(text)
    return Choice(plugin_name(text) or text, text, {})


def plugin_name(text: str) -> str | None:
    """The ``name`` a plug-in class declares (``name = "my-pdg"``), for an entry point
    ``"x:Class"`` that is not registered; None for a registered name, a factory function, a
    class that keeps the base class's ``"controller"`` or takes a shipped name, or one that
    cannot be loaded yet (building it says why)."""
    if text in _REGISTRY or text.startswith(COMPILED_PREFIX) or ":" not in text:
        return None
    try:
        obj = resolve(text)
    except RegistryError:
        return None
    name = getattr(obj, "name", None) if inspect.isclass(obj) else None
    ok = isinstance(name, str) and name.strip() == name and 0 < len(name) <= 64 \
        and name != "controller" and ":" not in name and name.isprintable() \
        and name not in shipped()  # a plug-in never passes for one of ours
    return name if ok else None


# -- entry points and options ----------------------------------------------------------------
def resolve(entry_point: str):
    """The object an entry point names (its module imported on first use)."""
    module_name, sep, attr = entry_point.partition(":")
    if not (sep and module_name and attr):
        raise RegistryError(f"entry point {entry_point!r} must look like 'package.module:Attr'"
                            f" or 'path/to/file.py:Attr'")
    if module_name.endswith(".py"):
        module = _module_from_file(Path(module_name))
    else:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise RegistryError(f"entry point {entry_point!r}: cannot import {module_name} "
                                f"({exc})") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise RegistryError(f"entry point {entry_point!r}: {module_name} has no {attr}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise RegistryError(f"entry point {entry_point!r} is not a class or function")
    return obj


def _module_from_file(path: Path):
    if not path.is_file():
        raise RegistryError(f"controller file {path} not found")
    name = f"armsim_plugin_{abs(hash(str(path.resolve())))}"
    if name in sys.modules:
        return sys.modules[name]
    spec_ = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec_)
    sys.modules[name] = module
    try:
        spec_.loader.exec_module(module)
    except Exception as exc:  # a user's file: report it on one line
        del sys.modules[name]
        raise RegistryError(f"controller file {path} failed to import: "
                            f"{type(exc).__name__}: {exc}") from None
    return module


def checkpoint_format(path: Path | str) -> str | None:
    """The ``"format"`` a checkpoint's JSON declares (``NAME.json``, ``NAME.npz``, ``NAME`` or
    a folder holding ``controller.json``), or None when it cannot be read (then the
    controller's own loader says why; ``controllers.checkpoint.declared_format``)."""
    from controllers.checkpoint import declared_format

    return declared_format(path)


def reads_checkpoint(name: str, path: Path | str) -> bool:
    """Whether a comparison's ``--checkpoint`` belongs to controller ``name``: it takes a
    ``checkpoint`` option, and the file is not of another registered controller's format
    (a file whose format is unknown goes to every taker, whose loader then names the
    problem)."""
    if "checkpoint" not in options_of(name):
        return False
    fmt = checkpoint_format(path)
    known = {s.checkpoint_format for s in _REGISTRY.values() if s.checkpoint_format}
    own = spec(name).checkpoint_format
    return fmt is None or fmt not in known or own is None or fmt == own


def _signature(factory) -> inspect.Signature:
    return inspect.signature(factory.__init__ if inspect.isclass(factory) else factory)


def options_of(name: str) -> dict[str, inspect.Parameter]:
    """The options a controller takes: its keyword parameters other than dt_s,
    voltage_limit_v and n_arms."""
    params = _signature(resolve(spec(name).entry_point)).parameters
    return {k: p for k, p in params.items() if k not in (*_RESERVED, "self")
            and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def is_vectorized(name: str) -> bool:
    return "n_arms" in _signature(resolve(spec(name).entry_point)).parameters


def _hints(name: str) -> dict:
    factory = resolve(spec(name).entry_point)
    try:
        return typing.get_type_hints(factory.__init__ if inspect.isclass(factory) else factory)
    except Exception:  # noqa: BLE001 - a user's annotations we cannot evaluate: skip types
        return {}


def option_type(name: str, key: str):
    """The type an option's value must have: its annotation, else its default's type, else
    None (anything)."""
    hint = _hints(name).get(key)
    if hint is not None:
        return hint
    default = options_of(name)[key].default
    return None if default is inspect.Parameter.empty or default is None else type(default)


def check_options(name: str, options: dict) -> None:
    """Every option must be a parameter of the controller, of a plain JSON type fitting its
    annotation or its default (numbers for float and int, strings for str and paths)."""
    known = options_of(name)
    for key, value in options.items():
        if key not in known:
            raise RegistryError(f"controller {name} has no option {key!r}"
                                f"{did_you_mean(key, known)}; its options: "
                                f"{', '.join(known) or 'none'}")
        want = option_type(name, key)
        if want is not None and not _fits(value, want):
            raise RegistryError(f"option {key} of controller {name} must be "
                                f"{_describe(want)}, got {short(value)}")


def _fits(value, tp) -> bool:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if tp is float:
        return isinstance(value, int | float) and not isinstance(value, bool) \
            and math.isfinite(value)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is bool:
        return isinstance(value, bool)
    if tp in (str, Path) or (inspect.isclass(tp) and issubclass(tp, Path)):
        return isinstance(value, str | Path)
    return True  # anything richer: the controller checks it


def _describe(tp) -> str:
    words = {float: "a finite number", int: "an integer", bool: "true or false",
             str: "a string", Path: "a file path", type(None): "null"}
    args = typing.get_args(tp) or (tp,)
    return " or ".join(words.get(a, getattr(a, "__name__", str(a))) for a in args)


def make_controller(name: str, dt_s: float, voltage_limit_v: float, n_arms: int = 1,
                    options: dict | None = None, per_arm: dict | None = None):
    """The controller ``name`` for N arms, with its options.

    Args:
        per_arm: options with one value per arm (arrays of length ``n_arms``, e.g. a gain
            for each candidate of a tuner's population), for a vectorised controller.

    Raises:
        RegistryError: unknown name, bad entry point or option (a UserError); the
            controller's own ValueError for a bad value becomes one too; per-arm options for
            a controller that is not vectorised.
    """
    s = spec(name)
    options = dict(options or {})
    check_options(name, options)
    factory = resolve(s.entry_point)
    vectorised = is_vectorized(name)
    if per_arm:
        unknown = set(per_arm) - set(options_of(name))
        if unknown:
            raise RegistryError(f"controller {name} has no option(s) {', '.join(sorted(unknown))}")
        if not vectorised:
            raise RegistryError(f"controller {name} is not vectorised: it takes no per-arm "
                                f"options")
        options.update(per_arm)

    def build(n: int | None):
        kwargs = {"dt_s": dt_s, "voltage_limit_v": voltage_limit_v, **options}
        if n is not None:
            kwargs["n_arms"] = n
        try:
            return factory(**kwargs)
        except UserError:
            raise
        except (TypeError, ValueError) as exc:
            raise RegistryError(f"controller {name}: {exc}") from None

    if vectorised:
        return build(n_arms)
    return build(None) if n_arms == 1 else PerArm([build(None) for _ in range(n_arms)])


# -- many arms ---------------------------------------------------------------------------
class PerArm:
    """N single-arm controllers side by side: arm k's values go to copy k."""

    def __init__(self, controllers: Sequence) -> None:
        self.parts = list(controllers)
        self.n = len(self.parts)
        self.name = getattr(self.parts[0], "name", type(self.parts[0]).__name__)
        self.reference_model = getattr(self.parts[0], "reference_model", None)

    def reset(self) -> None:
        for c in self.parts:
            c.reset()

    def compute(self, t_s: float, reference_rad, measured_rad) -> np.ndarray:
        r = np.broadcast_to(reference_rad, (self.n,))
        y = np.broadcast_to(measured_rad, (self.n,))
        return np.array([float(c.compute(t_s, float(r[k]), float(y[k])))
                         for k, c in enumerate(self.parts)])

    def describe(self) -> dict:
        first = self.parts[0]
        return first.describe() if hasattr(first, "describe") else {"name": self.name}


class Stacked:
    """Several controllers side by side, each driving a contiguous block of arms (a
    controller of one arm gets floats)."""

    def __init__(self, parts: Sequence, sizes: Sequence[int]) -> None:
        self.parts, self.sizes = list(parts), [int(s) for s in sizes]
        if len(self.parts) != len(self.sizes) or min(self.sizes, default=0) < 1:
            raise ValueError("need one size >= 1 per controller")
        self.n = sum(self.sizes)
        bounds = np.cumsum([0, *self.sizes])
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:],
                                                              strict=True)]
        self.name = "+".join(getattr(p, "name", type(p).__name__) for p in self.parts)

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    def compute(self, t_s: float, reference_rad, measured_rad):
        out = np.empty(self.n)
        r = np.broadcast_to(reference_rad, (self.n,))
        y = np.broadcast_to(measured_rad, (self.n,))
        for p, s, size in zip(self.parts, self._slices, self.sizes, strict=True):
            out[s] = p.compute(t_s, float(r[s][0]), float(y[s][0])) if size == 1 else \
                p.compute(t_s, r[s], y[s])
        return float(out[0]) if self.n == 1 else out
