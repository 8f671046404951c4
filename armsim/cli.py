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
