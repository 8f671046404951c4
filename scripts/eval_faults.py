#!/usr/bin/env python
"""Fault scenarios: how PID and ANN ride through plant faults during a step and a hold.

A thin shell: the command lives in armsim.experiments.commands.eval_faults (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("eval_faults")
