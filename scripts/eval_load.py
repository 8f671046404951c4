#!/usr/bin/env python
"""Robustness to the load: a payload grid, and a payload picked up and dropped during a run.

A thin shell: the command lives in armsim.experiments.commands.eval_load (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("eval_load")
