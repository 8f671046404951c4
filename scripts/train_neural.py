#!/usr/bin/env python
"""Train the neural-feedforward controller ann: identification data, inverse-dynamics network,
CMA-ES of its scalars in the batched MuJoCo loop, selection gate.

A thin shell: the command lives in armsim.experiments.commands.train_neural (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("train_neural")
