#!/usr/bin/env python
"""python scripts/train_neural_fly.py = the `armsim` subcommand it names (see --help)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too
from armsim.experiments.cli import main  # noqa: E402

if __name__ == "__main__":  # a spawned worker imports this file too
    main(prog="train_neural_fly.py")
