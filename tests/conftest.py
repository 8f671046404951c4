import os
import sys
from pathlib import Path

if not os.environ.get("MUJOCO_GL", "").strip():
    os.environ["MUJOCO_GL"] = "egl"
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
