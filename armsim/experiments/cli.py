"""The ``armsim`` command: one entry point with subcommands, the options several commands share
declared once, and the same outcomes for every command.

Exit codes: 0 done; 1 a failure (a diverged simulation, a full disk, a file that could not be
written completely, out of memory, a training without a result); 2 bad input (a flag, config
value or file), nothing simulated or written; 130 Ctrl-C (SIGINT), 143 SIGTERM. Always one
line on stderr, never a traceback for any of these (a programming error keeps its traceback,
so a bug stays visible). Results folders are complete or absent
(``armsim.results``).

``python scripts/NAME.py ...`` is the same as ``armsim SUBCOMMAND ...`` (:data:`SCRIPTS`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

from armsim.errors import (
    DivergenceError,
    ExportError,
    OutputError,
    TrainingError,
    UserError,
    cut,
    short,
)
from armsim.results import path_problem

MAX_MESSAGE = 2000  # characters of an error line; a long value inside is cut to its start
MUJOCO_GL_VALUES = ("", "egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true",
                    "1", "disable", "disabled", "off", "false", "0")
# subcommand -> (module under armsim.experiments.commands, one line of help)
COMMANDS = {
    "run": ("run", "one closed-loop run: metrics table, plot, MP4"),
    "eval": ("evals", "compare controllers: step tracking, payload grid, faults"),
    "scoreboard": ("scoreboard", "every controller on the held-out suite"),
    "prepare": ("prepare", "every tuner and trainer a plant's board needs, resumable"),
    "tune": ("tune", "tune a controller's gains on training cases, write a gains file"),
    "train": ("train", "train ann, ann-adaptive, ann-mrc, neural-fly or rl"),
    "sweep": ("sweep", "the network-size sweep (the study's Table 2), resumable"),
    "reproduce": ("reproduce", "every figure and table of the study into one folder"),
    "bench": ("bench", "speed, measured side by side in one run"),
    "identify": ("identify", "fit the plant to a real motor's record, write the fitted twin"),
    "fit-servo": ("fit_servo", "fit one twin to several servo records in closed loop"),
    "fit-emps": ("fit_emps", "fit the EMPS benchmark's model in closed loop, score the twin"),
    "fetch-emps": ("fetch_emps", "download the EMPS benchmark's two records, checked"),
    "import-record": ("import_record", "a servo's log (BAM JSON) as a servo record CSV"),
    "excite": ("excite", "an excitation to record on a bench (and its simulated record)"),
    "compare": ("compare", "lay several runs over one another (angle, error, voltage)"),
    "docs": ("docs", "write the generated tables of README.md and docs/ anew"),
    "export": ("export", "a controller as C for a microcontroller, checked against Python"),
    "analyze": ("analyze", "stability margins of a controller's sampled loop (python-control)"),
    "controllers": ("controllers", "every controller name: family, artifact, the command "
                                   "that made it"),
}
# scripts/NAME.py -> the subcommand line it stands for
SCRIPTS = {"run_arm.py": ["run"], "eval_step.py": ["eval", "step"],
           "eval_load.py": ["eval", "load"], "eval_faults.py": ["eval", "faults"],
           "eval_adaptation.py": ["eval", "adaptation"],
           "scoreboard.py": ["scoreboard"], "prepare.py": ["prepare"], "tune_pid.py": ["tune"],
           "train_ann.py": ["train", "ann"], "train_ann_mrc.py": ["train", "ann-mrc"],
           "train_ann_adaptive.py": ["train", "ann-adaptive"],
           "train_neural_fly.py": ["train", "neural-fly"],
           "train_rl.py": ["train", "rl"], "sweep_network_size.py": ["sweep"],
           "reproduce_paper.py": ["reproduce"], "bench.py": ["bench"],
           "export_controller.py": ["export"], "identify.py": ["identify"],
           "excite.py": ["excite"], "fit_servo.py": ["fit-servo"],
           "fit_emps.py": ["fit-emps"], "fetch_emps.py": ["fetch-emps"],
           "import_record.py": ["import-record"], "compare_runs.py": ["compare"],
           "update_docs.py": ["docs"], "analyze.py": ["analyze"],
           "list_controllers.py": ["controllers"]}


def one_line(message: str) -> str:
    """``message`` on one line, each run of over 300 non-blank characters cut, at most
    ``MAX_MESSAGE`` characters in all."""
    text = re.sub(r"\S{301,}", lambda m: cut(m.group(0), 60), " ".join(str(message).split()))
    return cut(text, MAX_MESSAGE)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``prog: error: ...``) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see --help)\n")


# -- argument types ----------------------------------------------------------------------
def number(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
           integer: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in a range; the message names the range."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{short(text)} is not {kind}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{short(text)} must be finite")
        if (value <= low if low_open else value < low) or value > high:
            lo = "(" if low_open else "["
            raise argparse.ArgumentTypeError(f"{cut(text, 60)} is outside {lo}{low:g}, "
                                             f"{high:g}]")
        return value

    parse.__name__ = "integer" if integer else "number"
    return parse


def integer(low: int, high: int) -> Callable[[str], int]:
    return number(low, high, integer=True)


def quantity_type(q) -> Callable[[str], float]:
    """The argparse type of a declared ``armsim.quantity.Quantity`` (its bounds)."""
    return number(q.low, q.high, low_open=q.low_open, integer=q.integer)


def payload_kg(text: str) -> float:
    """An argparse type: a payload mass, kg, within the project's one bound
    (``armsim.quantity.PAYLOAD_MASS``)."""
    from armsim.quantity import PAYLOAD_MASS

    return quantity_type(PAYLOAD_MASS)(text)


FIELD_DEFAULT = object()  # add_flag's default: the declaring field's (None: no default)


def add_flag(p, flag: str, source, name: str | None = None, *, default=FIELD_DEFAULT,
             help: str | None = None, **kw) -> None:
    """The flag of a declared quantity: ``source`` a ``Quantity``, or a dataclass whose field
    ``name`` (default: the flag's name) declares one (then the default is the field's unless
    ``default`` is given; None: the flag's value is None when it is not given, e.g. "the
    plant's"). Type, bounds, unit and help come from the declaration; ``help`` replaces its
    text, ``kw`` goes to ``add_argument`` (nargs, metavar, dest)."""
    from armsim.quantity import Quantity, default_of, quantity_of

    if isinstance(source, Quantity):
        q = source
        default = None if default is FIELD_DEFAULT else default
    else:
        name = name or flag.lstrip("-").replace("-", "_")
        q = quantity_of(source, name)
        default = default_of(source, name) if default is FIELD_DEFAULT else default
    if isinstance(default, tuple):
        default = list(default)
    def fmt(v) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    if isinstance(default, list):
        shown = " ".join(map(fmt, default)) if len(default) <= 4 else \
            f"{fmt(default[0])} ... {fmt(default[-1])}, {len(default)} values"
    else:
        shown = "none" if default is None else fmt(default)
    unit = f", {q.unit}" if q.unit else ""
    p.add_argument(flag, type=quantity_type(q), default=default,
                   help=f"{help or q.help}{unit} ({shown})", **kw)


def path_arg(text: str) -> Path:
    """An argparse type for a file or folder path (refuses what no file system takes)."""
    problem = path_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{cut(text, 60)}: {problem}")
    return Path(text)


def controller_choice(text: str) -> str:
    """An argparse type: a registered name, a gains file (shipped name or path) or an entry
    point ``module:Class`` / ``file.py:Class`` (``controllers.registry.choice``)."""
    from controllers import registry

    try:
        registry.choice(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def payload_change(text: str) -> tuple[float, float]:
    """An argparse type for ``T:KG`` (a payload change at T s to KG kg)."""
    try:
        t, kg = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T:KG, e.g. 3:1.5, got {text!r}") from None
    from armsim.quantity import PAYLOAD_MASS

    if not (math.isfinite(t) and 0 <= t <= 1e5) or PAYLOAD_MASS.problem(kg):
        raise argparse.ArgumentTypeError(f"{text!r}: need T in [0, 1e5] s and KG in "
                                         f"{PAYLOAD_MASS.bounds_text}")
    return t, kg


def option_value(controller: str, text: str) -> tuple[str, object]:
    """``NAME=VALUE`` of ``--option``, the value converted to the type of the option's
    annotation or default (a number for float and int, true/false for bool); other options
    take JSON, else the text."""
    from controllers import registry

    name, sep, raw = text.partition("=")
    name = name.strip()
    if not (sep and name):
        raise UserError(f"--option {short(text)}: expected NAME=VALUE, e.g. --option kp=30")
    known = registry.options_of(controller)
    if name not in known:
        raise UserError(f"--option {name}: controller {controller} has no option {name!r}"
                        f"{registry.did_you_mean(name, known)}; its options: "
                        f"{', '.join(known) or 'none'}")
    want = registry.option_type(controller, name)
    try:
        if want is float:
            value = float(raw)
            if not math.isfinite(value):
                raise ValueError
        elif want is int:
            value = int(raw)
        elif want is bool:
            value = {"true": True, "false": False}[raw.strip().lower()]
        elif want in (str, Path):
            value = raw
        else:
            try:
                value = json.loads(raw)
            except ValueError:
                value = raw
    except (ValueError, KeyError):
        what = {float: "a finite number", int: "an integer", bool: "true or false"}[want]
        raise UserError(f"--option {name}={short(raw)}: {name} must be {what}") from None
    return name, value


# -- option groups several commands share ---------------------------------------------------
FAULT_FLAGS = {"--noise-burst": "sensor_noise", "--encoder-dropout": "encoder_dropout",
               "--supply-sag": "supply_sag", "--torque-impulse": "torque_impulse"}
FAULT_HELP = {"sensor_noise": "extra Gaussian angle noise of STD rad for DUR s from T",
              "encoder_dropout": "encoder readings dropped for DUR s from T: the controller "
                                 "sees the last good reading (or RAD, a frozen reading)",
              "supply_sag": "supply voltage drops to V volts for DUR s from T",
              "torque_impulse": "external torque of NM N*m on the link for DUR s from T"}


def add_fault_args(p: argparse.ArgumentParser, payload: bool = True,
                   title: str = "plant faults (each repeatable; times in s from the start)"
                   ) -> None:
    """Flags for the faults of ``armsim.faults``; :func:`faults_from_args` collects them."""
    from armsim.faults import FLAG_FORMS, parse_fault_flag
    from armsim.params import ParamError

    def fault(kind: str):
        def parse(text: str):
            try:
                return parse_fault_flag(kind, text)
            except ParamError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None

        parse.__name__ = kind
        return parse

    g = p.add_argument_group(title)
    for flag, kind in FAULT_FLAGS.items():
        form = FLAG_FORMS[kind][0].split(" (")[0]
        g.add_argument(flag, type=fault(kind), action="append", default=None,
                       metavar=form.split(" or ")[0], help=f"{FAULT_HELP[kind]}; {form}")
    if payload:
        g.add_argument("--payload-change", type=payload_change, action="append", default=None,
                       metavar="T:KG", help="the payload becomes KG kg at T s, e.g. 3:1.5 "
                                            "(repeatable)")


def faults_from_args(args: argparse.Namespace, duration_s: float, supply_v: float,
                     run: str = "--duration") -> tuple:
    """The fault events of the flags of :func:`add_fault_args`, each checked to start inside
    the run (``run`` names what sets its length) and a sag to stay within the supply."""
    from armsim.faults import Faults
    from armsim.params import ParamError

    events = []
    for flag in FAULT_FLAGS:
        for f in getattr(args, flag[2:].replace("-", "_")) or ():
            if not f.start_s < duration_s:
                raise UserError(f"{flag} starts at {f.start_s:g} s, after the run ends "
                                f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")
            try:
                Faults((f,)).schedule(2, duration_s / 2, 1, supply_v)
            except ParamError as exc:
                raise UserError(f"{flag}: {exc}") from None
            events.append(f)
    for t, kg in getattr(args, "payload_change", None) or ():
        if not t < duration_s:
            raise UserError(f"--payload-change {t:g}:{kg:g} is at {t:g} s, after the run ends "
                            f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")
    return tuple(events)


def add_search_args(p: argparse.ArgumentParser, generations: int, popsize: int,
                    arms: str = "the arms of one plant") -> None:
    """The flags of a fit's CMA-ES (``armsim.training.ann.cma_search``), with its defaults."""
    p.add_argument("--generations", type=integer(1, 5000), default=generations,
                   help=f"CMA-ES generations (default {generations})")
    p.add_argument("--popsize", type=integer(4, 512), default=popsize,
                   help=f"CMA-ES population: {arms} (default {popsize})")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="seed of the search (default 0)")


def add_output_args(p: argparse.ArgumentParser, video: bool = True) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--out", type=path_arg, metavar="DIR",
                   help="results folder (default: a new timestamped folder under runs/)")
    g.add_argument("--overwrite", action="store_true",
                   help="replace an earlier armsim results folder at --out")
    if video:
        g.add_argument("--no-video", action="store_true", help="skip the MP4")
        g.add_argument("--fps", type=number(1, 240), default=30.0, help="video frames/s (30)")
        g.add_argument("--width", type=integer(16, 1920), default=640,
                       help="video width, px (640)")
        g.add_argument("--height", type=integer(16, 1080), default=480,
                       help="video height, px (480)")
        g.add_argument("--live-plot", action="store_true",
                       help="add a strip under each view with the angle and the reference "
                            "over the last 4 s")


def add_comparison_args(p: argparse.ArgumentParser, default=("pid", "ann-mrc")) -> None:
    """The flags every controller comparison shares."""
    p.add_argument("--controllers", nargs="+", type=controller_choice, default=list(default),
                   metavar="NAME",
                   help="controllers to compare, in this order: registered names, gains files "
                        "(a path, or a shipped name such as pid-tuned) or entry points "
                        f"'module:Class' / 'file.py:Class' (default: {' '.join(default)})")
    p.add_argument("--gains", nargs="+", type=controller_choice, default=[], metavar="FILE",
                   help="gains files to compare after --controllers")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config: the plant, sensor and timing of every run "
                        "(see `armsim run --help`)")
    from armsim.experiments.plants import add_plant_arg

    add_plant_arg(p)
    p.add_argument("--checkpoint", type=path_arg,
                   help="a checkpoint for the controllers that read its format (ann or "
                        "ann-mrc; default: each one's shipped checkpoint)")


def comparison_controllers(args: argparse.Namespace) -> list[str]:
    """--controllers then --gains, each once; on a ``--plant``, its gains files for the names
    it has (``armsim.experiments.plants``), a checkpoint-reading name only with --checkpoint,
    and a model-based law only as its tuned gains (the model is the plant's)."""
    given = list(dict.fromkeys(list(args.controllers) + list(getattr(args, "gains", []) or [])))
    if getattr(args, "plant", None) is None:
        return given
    from armsim.experiments.plants import plant
    from controllers.registry import choice

    spec, out = plant(args.plant), []
    for c in given:
        text, extra = spec.resolve(c)
        if extra and args.checkpoint is None:
            raise UserError(f"{c} on plant {spec.name}: give its artifact as --checkpoint "
                            f"{next(iter(extra.values()))}")
        if not text.endswith(".json") and spec.model_options(choice(text).controller):
            raise UserError(f"{c} on plant {spec.name}: a model-based law needs the plant's "
                            f"model; compare its tuned gains ({c}-tuned)")
        out.append(text)
    return out


def args_for_manifest(args: argparse.Namespace) -> dict:
    """``vars(args)`` with faults as dicts and paths as strings (JSON-ready)."""
    from dataclasses import asdict, is_dataclass

    def plain(v):
        if is_dataclass(v):
            return {"kind": getattr(v, "kind", type(v).__name__), **asdict(v)}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return str(v) if isinstance(v, Path) else v

    return {k: plain(v) for k, v in vars(args).items() if not callable(v)}


OUTPUT_FLAGS = ("--out", "--overwrite", "--quiet")
# where a command runs never changes its numbers: not part of the command that remakes them
EXECUTOR_FLAGS = ("--executor", "--jobs", "--address")
VALUED_FLAGS = ("--out", "--run-dir", "--executor", "--jobs", "--address", "--threads")


def add_executor_args(p: argparse.ArgumentParser, points: str, shards: bool = False) -> None:
    """``--executor``, ``--jobs`` and ``--address`` (``armsim.executors``): where the
    command's ``points`` run; with ``shards``, ``--shards`` too (the plants of each
    generation of a population search, ``armsim.training.population``)."""
    from armsim.executors import EXECUTORS

    g = p.add_argument_group("where it runs (the same numbers on any executor and any number "
                             "of workers)")
    g.add_argument("--executor", choices=EXECUTORS, default="local",
                   help=f"local: this machine (default); ray: Ray tasks, one per {points}")
    g.add_argument("--jobs", type=integer(1, 256), default=1,
                   help="local worker processes, or the CPUs of a Ray instance started here "
                        "(default 1: in this process)")
    g.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="a running Ray cluster (with --executor ray; default: start a local "
                        "Ray instance)")
    if shards:
        g.add_argument("--shards", type=integer(1, 1000), default=1,
                       help="plants per generation: the population split into this many "
                            "groups of candidates, each one batched plant that a worker runs "
                            "(it sets the bits, the executor does not; default 1, the whole "
                            "population in one plant, as the shipped files were made)")


@contextlib.contextmanager
def executor_of(args: argparse.Namespace):
    """The executor of ``add_executor_args``'s flags, started (a cluster that does not
    answer fails here, one line), shut down on leaving; None for one local job (the
    command's own loop, in this process).

    Raises:
        UserError: --address without --executor ray, or Ray cannot be started or reached.
    """
    from armsim.executors import make_executor

    if args.address and args.executor != "ray":
        raise UserError("--address needs --executor ray")
    if args.executor == "local" and args.jobs == 1:
        yield None
        return
    executor = make_executor(args.executor, args.jobs, args.address, persistent=True)
    try:
        if hasattr(executor, "start"):
            executor.start()
        yield executor
    finally:
        if hasattr(executor, "shutdown"):
            executor.shutdown()


def command_line(script: str, argv: list[str], drop: tuple[str, ...] = OUTPUT_FLAGS) -> str:
    """``python scripts/SCRIPT ARGS`` without the flags in ``drop`` (and the value of
    ``--out``): the command that regenerates a result, wherever it is written."""
    import shlex

    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        flag = a.split("=", 1)[0]
        if flag in drop:
            skip = flag in VALUED_FLAGS and "=" not in a
            continue
        kept.append(a)
    return " ".join(["python", f"scripts/{script}", *map(shlex.quote, kept)])


# -- running a command ------------------------------------------------------------------------
class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived."""

    def __init__(self, signum: int) -> None:
        super().__init__()
        self.signum = signum


class _QuietPipe:
    """stdout that goes quiet when its reader has gone (``| head``): the run still finishes
    and writes its files, and no BrokenPipeError ends it."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _drop(self) -> None:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._drop()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._drop()

    def __getattr__(self, name):
        return getattr(self._stream, name)


class Runner:
    """One command run: its signal handlers (SIGINT and SIGTERM alike; SIGXFSZ ignored, so a
    file-size limit fails a write instead of killing the process) and its outcome."""

    def __init__(self, prog: str) -> None:
        self.prog, self.signum, self.closing = prog, None, False

    def on_signal(self, signum, frame) -> None:
        from armsim.io import defer_signal, note_signal

        note_signal(signum)
        if defer_signal(signum):  # a temporary file is being made: handled once it is known
            return
        if self.closing or self.signum is not None:  # already stopping: finish the cleanup
            self.signum = self.signum or signum
            return
        self.signum = signum
        raise Interrupted(signum)

    def say(self, message: str, error: bool = True) -> None:
        try:
            print(f"{self.prog}: {'error: ' if error else ''}{one_line(message)}",
                  file=sys.stderr)
        except (BrokenPipeError, ValueError):
            pass

    def __call__(self, main: Callable[[], int]) -> int:
        from armsim.io import note_signal

        note_signal(None)
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self.on_signal)
            handlers[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        stdout, sys.stdout = sys.stdout, _QuietPipe(sys.stdout)
        try:
            try:
                gl = os.environ.get("MUJOCO_GL", "")
                if gl.strip().lower() not in MUJOCO_GL_VALUES:
                    raise UserError(f"MUJOCO_GL={short(gl)} is not a rendering backend MuJoCo "
                                    f"knows; use egl (the default), osmesa or glfw, or leave "
                                    f"it unset")
                code = main()
                if self.signum is not None:
                    raise Interrupted(self.signum)
                return code
            except KeyboardInterrupt:
                raise
            except BaseException:
                if self.signum is not None:  # an error the signal caused: report the signal
                    raise Interrupted(self.signum) from None
                raise
        except KeyboardInterrupt as exc:
            self.closing = True
            signum = self.signum or getattr(exc, "signum", None) or signal.SIGINT
            what = "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted"
            self.say(f"{what}; {str(exc) or 'no results folder was written'}", error=False)
            return 128 + int(signum)
        except UserError as exc:
            self.say(str(exc))
            return 2
        except (DivergenceError, ExportError, OutputError, TrainingError) as exc:
            self.say(str(exc))
            return 1
        except MemoryError:
            self.say("out of memory; shorten the run (--duration) or use fewer arms")
            return 1
        except OSError as exc:  # a file that could not be read or written
            where = f"{cut(exc.filename)}: " if getattr(exc, "filename", None) else ""
            self.say(f"{where}{exc.strerror or exc}")
            return 1
        finally:
            self.closing = True
            try:
                sys.stdout.flush()  # while a closed pipe is still quieted
            finally:
                sys.stdout = stdout
                for sig, old in handlers.items():
                    signal.signal(sig, old)
                note_signal(None)  # the command's signal ends with it (a caller's plant runs on)


def _doc(module) -> str:
    return (module.__doc__ or "").split("\n\n")[0]


def _fill(p: argparse.ArgumentParser, module, name: str | None = None) -> None:
    """A command's arguments: a module's own, or the subcommand ``name`` of a module that
    groups several (``SUBCOMMANDS``: name -> (arguments, main, summary))."""
    if name is None and hasattr(module, "SUBCOMMANDS"):
        sub = p.add_subparsers(dest="subcommand", metavar="WHICH", required=True,
                               parser_class=ArgumentParser)
        for key, (_, _, summary) in module.SUBCOMMANDS.items():
            _fill(sub.add_parser(key, help=summary, description=summary), module, key)
        return
    arguments, run = (module.arguments, module.main) if name is None else \
        module.SUBCOMMANDS[name][:2]
    arguments(p)
    p.set_defaults(main=run)


def build_parser(line: list[str] | None = None, prog: str = "armsim") -> ArgumentParser:
    """The parser of ``armsim`` (every subcommand), or of one command ``line`` (e.g.
    ``["eval", "step"]``) under the name ``prog``."""
    if line:
        module = importlib.import_module(f"armsim.experiments.commands.{COMMANDS[line[0]][0]}")
        p = ArgumentParser(prog=prog, description=_doc(module) if len(line) == 1 else
                           module.SUBCOMMANDS[line[1]][2])
        _fill(p, module, line[1] if len(line) > 1 else None)
        return p
    top = ArgumentParser(prog=prog, description="armsim: DC-motor position control of a "
                                                "robot arm in MuJoCo; one subcommand per task.")
    sub = top.add_subparsers(dest="command", metavar="COMMAND", required=True,
                             parser_class=ArgumentParser)
    for name, (module_name, summary) in COMMANDS.items():
        module = importlib.import_module(f"armsim.experiments.commands.{module_name}")
        _fill(sub.add_parser(name, help=summary, description=_doc(module)), module)
    return top


def _command_line(argv: list[str]) -> list[str] | None:
    """The command (and subcommand) ``argv`` starts with, e.g. ``["eval", "step"]``; None
    where it names none."""
    if not argv or argv[0] not in COMMANDS:
        return None
    module = importlib.import_module(f"armsim.experiments.commands.{COMMANDS[argv[0]][0]}")
    if not hasattr(module, "SUBCOMMANDS"):
        return argv[:1]
    return argv[:2] if len(argv) > 1 and argv[1] in module.SUBCOMMANDS else None


def run(argv: list[str], prog: str | None = None) -> int:
    """Parse and run one command line in this process; the exit code of the module
    docstring. ``prog``: a ``scripts/NAME.py`` (its subcommand, help under its name), else
    ``armsim`` with the subcommand first in ``argv``."""
    runner = Runner(prog or "armsim")
    if threading.current_thread() is threading.main_thread():  # a signal while importing
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, runner.on_signal)

    def parse_and_run() -> int:
        if prog in SCRIPTS:
            args = build_parser(SCRIPTS[prog], prog).parse_args(argv)
            args.script_argv = list(argv)
        elif line := _command_line(argv):  # one command's parser: its imports only
            args = build_parser(line, " ".join([runner.prog, *line])).parse_args(
                argv[len(line):])
            args.script_argv = list(argv[len(line):])
        else:  # --help, or a command line the full parser's error names
            args = build_parser(prog=runner.prog).parse_args(argv)
            args.script_argv = list(argv[1 + ("subcommand" in vars(args)):])
        return args.main(args)

    try:
        return runner(parse_and_run)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """The ``armsim`` console entry point, and every ``scripts/NAME.py`` (``prog``)."""
    sys.exit(run(sys.argv[1:] if argv is None else list(argv), prog))


if __name__ == "__main__":  # python -m armsim.experiments.cli SUBCOMMAND ... (= armsim ...)
    main()
