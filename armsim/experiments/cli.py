"""Shared command-line plumbing: one-line errors with exit code 2, no tracebacks for user
mistakes, and checked argument types."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from armsim.errors import DivergenceError, UserError
from armsim.io import available_cores  # noqa: F401 (the CLIs' default --jobs/--threads)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``prog: error: ...``) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def number(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
           integer: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in a range; the message names the range."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} must be finite")
        if (value <= low if low_open else value < low) or value > high:
            lo = "(" if low_open else "["
            raise argparse.ArgumentTypeError(f"{text} is outside {lo}{low:g}, {high:g}]")
        return value

    parse.__name__ = "integer" if integer else "number"
    return parse


def writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) and check that a file can be written there."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"output folder {path} is not writable: {exc.strerror or exc}") from None
    return path


def run_main(main: Callable[[list[str] | None], int], prog: str,
             argv: list[str] | None = None) -> None:
    """Run ``main``; a UserError becomes one line on stderr and exit code 2, a
    DivergenceError one line and exit code 1; Ctrl-C (SIGINT) one line and exit code 130."""
    try:
        code = main(argv)
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 2
    except DivergenceError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt as exc:  # a script may raise one with a message of its own
        print(f"{prog}: {str(exc) or 'interrupted; finished results are kept'}", file=sys.stderr)
        code = 130
    sys.exit(code)


def output_dir(path: Path | None, prefix: str, overwrite: bool = False) -> Path:
    """The results folder: ``path`` (refused if it holds files, unless ``overwrite``), or a new
    timestamped folder under ``runs/``."""
    from armsim.experiments.results import new_run_dir

    if path is None:
        try:
            return new_run_dir("runs", prefix=prefix)
        except OSError as exc:
            raise UserError(f"cannot create a results folder under runs/: "
                            f"{exc.strerror or exc}; pass --out DIR") from None
    check_output_dir(path, overwrite)
    return writable_dir(path)


def check_output_dir(path: Path, overwrite: bool = False) -> None:
    """The rule of :func:`output_dir`, without creating anything."""
    if path.exists() and not path.is_dir():
        raise UserError(f"output folder {path} is a file; choose another --out")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise UserError(f"output folder {path} already holds files; pass --overwrite to "
                        f"replace them, or choose another --out")


def fault_flag(kind: str) -> Callable[[str], object]:
    """An argparse type for one fault in its command-line form (``armsim.faults.FLAG_FORMS``)."""
    from armsim.faults import parse_fault_flag
    from armsim.params import ParamError

    def parse(text: str):
        try:
            return parse_fault_flag(kind, text)
        except ParamError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = kind
    return parse


def payload_change(text: str) -> tuple[float, float]:
    """An argparse type for ``T:KG`` (a payload change at T s to KG kg)."""
    try:
        t, kg = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T:KG, e.g. 3:1.5, got {text!r}") from None
    if not (math.isfinite(t) and math.isfinite(kg) and 0 <= t <= 1e5 and 0 <= kg <= 100):
        raise argparse.ArgumentTypeError(f"{text!r}: need T in [0, 1e5] s and KG in [0, 100]")
    return t, kg


FAULT_FLAGS = {"--noise-burst": "sensor_noise", "--encoder-dropout": "encoder_dropout",
               "--supply-sag": "supply_sag", "--torque-impulse": "torque_impulse"}


def add_fault_args(p: argparse.ArgumentParser, payload: bool = True,
                   title: str = "plant faults (each repeatable; times in s from the start)"
                   ) -> None:
    """Flags for the faults of ``armsim.faults``; :func:`faults_from_args` collects them."""
    from armsim.faults import FLAG_FORMS

    g = p.add_argument_group(title)
    helps = {"sensor_noise": "extra Gaussian angle noise of STD rad for DUR s from T",
             "encoder_dropout": "encoder readings dropped for DUR s from T: the controller sees "
                                "the last good reading (or RAD, a frozen reading)",
             "supply_sag": "supply voltage drops to V volts for DUR s from T",
             "torque_impulse": "external torque of NM N*m on the link for DUR s from T"}
    for flag, kind in FAULT_FLAGS.items():
        form = FLAG_FORMS[kind][0].split(" (")[0]
        g.add_argument(flag, type=fault_flag(kind), action="append", default=None,
                       metavar=form.split(" or ")[0], help=f"{helps[kind]}; {form}")
    if payload:
        g.add_argument("--payload-change", type=payload_change, action="append", default=None,
                       metavar="T:KG", help="the payload becomes KG kg at T s, e.g. 3:1.5")


def faults_from_args(args: argparse.Namespace, payload: bool = True):
    """The ``armsim.faults.Faults`` of the flags of :func:`add_fault_args` (with ``payload``,
    the ``--payload-change`` flags too, where the parser has them)."""
    from armsim.faults import Faults, PayloadChange

    events = [f for flag in FAULT_FLAGS for f in getattr(args, flag[2:].replace("-", "_")) or ()]
    if payload:
        events += [PayloadChange(t, kg) for t, kg in getattr(args, "payload_change", None) or ()]
    return Faults(tuple(events))


def args_for_manifest(args: argparse.Namespace) -> dict:
    """``vars(args)`` with faults as dicts and paths as strings (JSON-ready)."""
    from dataclasses import asdict, is_dataclass

    def plain(v):
        if is_dataclass(v):
            return {"kind": getattr(v, "kind", type(v).__name__), **asdict(v)}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return str(v) if isinstance(v, Path) else v

    return {k: plain(v) for k, v in vars(args).items()}


def check_fault_flags(args: argparse.Namespace, duration_s: float, supply_v: float,
                      run: str = "--duration") -> None:
    """Each fault flag must start inside the run and a sag stay within the supply; the
    message names the flag (``run`` names what sets the duration)."""
    from armsim.faults import Faults
    from armsim.params import ParamError

    for flag in FAULT_FLAGS:
        for f in getattr(args, flag[2:].replace("-", "_")) or ():
            if not f.start_s < duration_s:
                raise UserError(f"{flag} starts at {f.start_s:g} s, after the run ends "
                                f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")
            try:
                Faults((f,)).schedule(2, duration_s / 2, 1, supply_v)
            except ParamError as exc:
                raise UserError(f"{flag}: {exc}") from None
    for t, kg in getattr(args, "payload_change", None) or ():
        if not t < duration_s:
            raise UserError(f"--payload-change {t:g}:{kg:g} is at {t:g} s, after the run ends "
                            f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")


def add_output_args(p: argparse.ArgumentParser, video: bool = True) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--out", type=Path, metavar="DIR",
                   help="results folder (default: a new timestamped folder under runs/)")
    g.add_argument("--overwrite", action="store_true",
                   help="allow --out to be a folder that already holds results")
    if video:
        g.add_argument("--no-video", action="store_true", help="skip the MP4")
        g.add_argument("--fps", type=number(1, 240), default=30.0, help="video frames/s (30)")
        g.add_argument("--width", type=number(16, 1920, integer=True), default=640,
                       help="video width, px (640)")
        g.add_argument("--height", type=number(16, 1080, integer=True), default=480,
                       help="video height, px (480)")
        g.add_argument("--live-plot", action="store_true",
                       help="add a strip under each view with the angle and the reference over "
                            "the last 4 s (off by default)")


def controller_name(text: str) -> str:
    """An argparse type: a registered controller name or an entry point ``module:Class``."""
    from armsim.experiments import registry

    try:
        registry.spec(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_comparison_args(p: argparse.ArgumentParser) -> None:
    """The flags every controller-comparison script shares."""
    p.add_argument("--controllers", nargs="+", type=controller_name, default=["pid", "ann"],
                   metavar="NAME",
                   help="controllers to compare, in this order: registered names or entry "
                        "points 'module:Class' / 'file.py:Class' (default: pid ann)")
    p.add_argument("--config", type=Path, help="JSON experiment config (see run_arm.py --help)")
    p.add_argument("--checkpoint", type=Path, help="ANN checkpoint (default: the shipped one)")
