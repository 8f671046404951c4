#!/usr/bin/env python
"""Train a reinforcement-learning controller (PPO) on armsim/ArmPosition-v0.

A thin shell: the command lives in armsim.experiments.commands.train_rl (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.commands.train_rl import cli  # noqa: E402

if __name__ == "__main__":
    cli()
