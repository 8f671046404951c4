#!/usr/bin/env python
"""Step tracking: PID and ANN on the same references (a single step and random steps).

A thin shell: the command lives in armsim.experiments.commands.eval_step (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("eval_step")
