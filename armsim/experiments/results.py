"""Results folders, manifests (configuration, versions, git commit) and tables; every file is
written atomically (``armsim.io``)."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from armsim.io import atomic_write_json, atomic_write_text
from armsim.metrics import format_cell

REPO_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = ("armsim", "mujoco", "numpy", "torch", "control", "scipy", "matplotlib", "imageio",
             "imageio-ffmpeg")


def git_commit() -> str:
    """The repository's HEAD commit (with '-dirty' if the tree has changes), or 'unknown'."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                              text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO_ROOT, capture_output=True, text=True, timeout=5).stdout
        return head + ("-dirty" if dirty.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict:
    """When, with what and from which commit: the head of every manifest and checkpoint."""
    return {"created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "git_commit": git_commit(), "versions": versions()}


def manifest(config: dict, **extra) -> dict:
    """A manifest: :func:`provenance`, the configuration and extra fields."""
    return {**provenance(), "config": config, **extra}


def new_run_dir(root: Path | str = "runs", prefix: str = "") -> Path:
    """A new timestamped folder under ``root`` (never an existing one)."""
    root = Path(root)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{prefix}{stamp}"
    path, k = base, 1
    while path.exists():
        path = Path(f"{base}-{k}")
        k += 1
    path.mkdir(parents=True)
    return path


def write_table(rows: list[dict], stem: Path | str, title: str = "") -> list[Path]:
    """Write rows (dicts with the same keys) as ``stem.md``, ``stem.csv`` and ``stem.json``."""
    import csv
    import io
    import math

    stem = Path(stem)
    keys = list(rows[0]) if rows else []
    md = ([f"### {title}", ""] if title else []) + [markdown_table(rows)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    paths = [stem.with_suffix(".md"), stem.with_suffix(".csv"), stem.with_suffix(".json")]
    atomic_write_text(paths[0], "\n".join(md) + "\n")
    atomic_write_text(paths[1], buf.getvalue())
    atomic_write_json(paths[2], [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                                  for k, v in r.items()} for r in rows])
    return paths


def markdown_table(rows: list[dict]) -> str:
    """The same table as ``write_table``'s .md, as a string."""

    keys = list(rows[0]) if rows else []
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(format_cell(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)
