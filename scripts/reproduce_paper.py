#!/usr/bin/env python
"""Regenerate every figure and table of the study on our plant into one folder, with a

A thin shell: the command lives in armsim.experiments.commands.reproduce_paper (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("reproduce_paper")
