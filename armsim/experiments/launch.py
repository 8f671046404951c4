"""Start a command so that a signal is handled from its first line: importing a command pulls
in numpy, MuJoCo and more (a second or two on a loaded machine), and a Ctrl-C or SIGTERM in
that time must also end in one line and exit 130 or 143, with nothing written.

``scripts/NAME.py`` calls :func:`launch` with its name; the handlers installed here are
replaced by ``cli.run_main``'s once the command runs.
"""

from __future__ import annotations

import importlib
import signal
import sys

_received: list[int] = []


def _stop(signum, frame) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


def launch(name: str) -> None:
    """Import ``armsim.experiments.commands.NAME`` and run its ``cli()``."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    try:
        cli = importlib.import_module(f"armsim.experiments.commands.{name}").cli
    except KeyboardInterrupt:
        signum = _received[-1] if _received else signal.SIGINT
        what = "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted"
        print(f"{name}.py: {what} while starting; nothing was written", file=sys.stderr)
        sys.exit(128 + int(signum))
    cli()
