#!/usr/bin/env python
"""Network-size sweep, the study's Table 2: train the ANN controller at each hidden size and

A thin shell: the command lives in armsim.experiments.commands.sweep_network_size (see --help).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a clone, too

from armsim.experiments.launch import launch  # noqa: E402

if __name__ == "__main__":
    launch("sweep_network_size")
