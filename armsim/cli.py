"""Shared command-line plumbing: one-line errors with exit code 2, no tracebacks for user
mistakes, and checked argument types."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from armsim.errors import UserError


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
    """Run ``main``; a UserError becomes one line on stderr and exit code 2; Ctrl-C exits 130."""
    try:
        code = main(argv)
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 2
    except RuntimeError as exc:
        from armsim.sim import DivergenceError

        if not isinstance(exc, DivergenceError):
            raise
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; finished results are kept", file=sys.stderr)
        code = 130
    sys.exit(code)


def output_dir(path: Path | None, prefix: str, overwrite: bool = False) -> Path:
    """The results folder: ``path`` (refused if it holds files, unless ``overwrite``), or a new
    timestamped folder under ``runs/``."""
    from armsim.results import new_run_dir

    if path is None:
        return new_run_dir("runs", prefix=prefix)
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise UserError(f"output folder {path} already holds files; pass --overwrite to "
                        f"replace them, or choose another --out")
    return writable_dir(path)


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
