"""Gains files: a controller and its options, as a tuner found them, with how it found them.

A gains file is JSON::

    {"format": "armsim-gains/1", "name": "pid-tuned", "controller": "pid",
     "options": {"kp": ..., "ki": ..., "kd": ...},
     "metric": "ReferenceModelMSE", "objective": {...}, "training_cases": {...},
     "bounds": {...}, "optimiser": {...},
     "command": "python scripts/tune_pid.py ...", "versions": {...}}

Only ``controller`` and ``options`` (and ``name``, the label in tables) matter to a run; the
rest says where the numbers came from. ``scripts/tune_pid.py`` writes them; ``run_arm.py
--gains``, the eval scripts' ``--gains`` and ``--controllers`` and the scoreboard read them.
The file holds nothing that changes from one run of its command to the next (no clock, no git
commit), so rerunning the command (``command``, plus ``--out FILE``) regenerates it byte for
byte on the same software (``versions``).

The shipped files live in ``controllers/gains/`` and are also found by name
(``pid-tuned`` for ``controllers/gains/pid-tuned.json``).
"""

from __future__ import annotations

import importlib.util
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.config import ConfigError, read_json
from armsim.io import atomic_write_text

FORMAT = "armsim-gains/1"


def shipped_dir() -> Path:
    """``controllers/gains/`` (found without importing the controllers package)."""
    spec = importlib.util.find_spec("controllers")
    if spec is None or not spec.submodule_search_locations:
        raise UserError("the controllers package is not installed; cannot find its gains/")
    return Path(list(spec.submodule_search_locations)[0]) / "gains"


def shipped() -> dict[str, Path]:
    """Name -> path of every shipped gains file."""
    d = shipped_dir()
    return {p.stem: p for p in sorted(d.glob("*.json"))} if d.is_dir() else {}


def path_of(text: str) -> Path | None:
    """The gains file a controller choice names (a shipped name or a ``.json`` path), else
    None (then it is a registered name or an entry point)."""
    from armsim.experiments import registry

    if text in registry.names() or ":" in text:
        return None
    if text in shipped():
        return shipped()[text]
    if text.lower().endswith(".json"):
        return Path(text)
    return None


@dataclass(frozen=True)
class Gains:
    """A gains file's controller, options and label (``data``: the whole file)."""

    name: str
    controller: str
    options: dict
    path: Path
    data: dict = field(repr=False, default_factory=dict)


def read(path: Path | str) -> Gains:
    """Read and check a gains file: its controller registered, its options valid for it.

    Raises:
        ConfigError: not found, not JSON, not a gains file, or a bad controller or option
            (one line naming the file).
    """
    from armsim.experiments import registry

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: gains file not found")
    data = read_json(path)
    if not (isinstance(data, dict) and data.get("format") == FORMAT):
        raise ConfigError(f"{path}: not a gains file (no \"format\": \"{FORMAT}\"); write one "
                          f"with scripts/tune_pid.py")
    controller, options = data.get("controller"), data.get("options")
    if not isinstance(controller, str) or not isinstance(options, dict):
        raise ConfigError(f"{path}: a gains file needs \"controller\" (a name) and \"options\" "
                          f"(an object)")
    try:
        registry.check_options(controller, options)
    except UserError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    name = data.get("name") if isinstance(data.get("name"), str) else path.stem
    return Gains(name, controller, dict(options), path, data)


def lookup(text: str) -> Gains | None:
    """The gains of a controller choice, or None if it names a controller itself."""
    path = path_of(text)
    return None if path is None else read(path)


def label(text: str) -> str:
    """What tables call a controller choice: a gains file's ``name``, else the text."""
    g = lookup(text)
    return text if g is None else g.name


def write(path: Path | str, data: dict) -> None:
    """Write a gains file atomically (keys in the given order, floats exactly)."""
    for k, v in data.get("options", {}).items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"option {k} is not finite: {v}")
    atomic_write_text(path, json.dumps({"format": FORMAT, **data}, indent=2) + "\n")
