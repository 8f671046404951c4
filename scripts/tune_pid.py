#!/usr/bin/env python
"""Tune the gains of pid or pid2dof on training references only, and write a gains file.

A thin shell: the command lives in armsim.experiments.commands.tune_pid (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.commands.tune_pid import cli  # noqa: E402

if __name__ == "__main__":
    cli()
