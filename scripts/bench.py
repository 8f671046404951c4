#!/usr/bin/env python
"""Benchmarks, measured side by side in one run (medians of repeats), printed and saved as JSON.

A thin shell: the command lives in armsim.experiments.commands.bench (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("bench")
