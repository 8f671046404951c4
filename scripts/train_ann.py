#!/usr/bin/env python
"""Train the neural controller: identification data, NARX plant model, model-reference

A thin shell: the command lives in armsim.experiments.commands.train_ann (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("train_ann")
