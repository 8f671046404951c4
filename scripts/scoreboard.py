#!/usr/bin/env python
"""The controller scoreboard: every controller on one fixed suite of held-out cases.

A thin shell: the command lives in armsim.experiments.commands.scoreboard (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.commands.scoreboard import cli  # noqa: E402

if __name__ == "__main__":
    cli()
