#!/usr/bin/env python
"""Run one closed-loop experiment of the DC-motor arm and write its results folder.

A thin shell: the command lives in armsim.experiments.commands.run_arm (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("run_arm")
