"""A training run of the neural-feedforward controller ``ann``: its trainer's four stages
(``registry.trainer("ann")``, ``controllers.ann_ff.train``) with progress, the checkpoint, and
the run folder (``progress.log``, ``training.json``: configuration, timings, reports and a
check on the scoreboard's held-out nominal cases beside the tuned 2-DOF PIDs).

The checkpoint holds nothing that changes from one run of the same command to the next (no
clock, no git commit: those are in ``training.json``), so the command that made it
(``command`` in its JSON) rewrites it byte for byte on the same software.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from armsim.experiments import registry
from armsim.experiments.results import manifest, versions
from armsim.io import atomic_write_json, atomic_writer
from armsim.reference_model import ReferenceModel

CONTROLLER = "ann"  # the registered name whose trainer runs
CHECK_BASELINES = ("pid2dof-tuned", "pid2dof-ff-tuned", "pid2dof-ff-robust")


class ProgressLog:
    """One line per step of progress, with the seconds since the start, to ``log`` (the
    terminal) and to a file, written atomically: it appears, complete, when the run ends
    (and never, as any file of a failed run, when it fails)."""

    def __init__(self, path: Path, log: Callable[[str], None] | None = print) -> None:
        self.t0 = time.perf_counter()
        self._cm = atomic_writer(path, text=True)
        self._fh = self._cm.__enter__()
        self._log = log

    def __call__(self, message: str) -> None:
        line = f"[{time.perf_counter() - self.t0:7.1f} s] {message}"
        if self._log:
            self._log(line)
        self._fh.write(line + "\n")
        self._fh.flush()

    def close(self, ok: bool = True) -> None:
        if ok:
            self._cm.__exit__(None, None, None)
        else:
            self._cm.__exit__(RuntimeError, RuntimeError("failed"), None)


def held_out_check(checkpoint: Path) -> dict:
    """The new controller and the shipped tuned 2-DOF PIDs on the scoreboard's nominal
    held-out cases (``training_rl.evaluate_held_out``: test seeds x payloads, 20 s)."""
    from armsim.experiments import gains
    from armsim.experiments.training_rl import evaluate_held_out

    controllers = {CONTROLLER: {"checkpoint": str(checkpoint)}}
    for name in CHECK_BASELINES:
        g = gains.lookup(name) if name in gains.shipped() else None
        if g is not None:
            controllers[name] = (g.controller, g.options)
    table = {}
    for label, spec in controllers.items():
        name, options = (CONTROLLER, spec) if label == CONTROLLER else spec
        table[label] = evaluate_held_out({name: options})[name]
    return table


def train(cfg, checkpoint: Path, run_dir: Path, command: str, log: Callable[[str], None]
          | None = print, check: bool = True) -> dict:
    """Train, write the checkpoint and ``run_dir/{progress.log,training.json}``.

    Args:
        cfg: the trainer's ``TrainConfig``.
        checkpoint: the checkpoint's JSON path (its npz beside it).
        run_dir: the run folder (exists).
        command: the command line, kept in the checkpoint.
        log: where progress lines go (None: only the progress file).
        check: run the held-out check after training.

    Returns:
        The summary written to ``training.json``.
    """
    trainer = registry.trainer(CONTROLLER)
    progress = ProgressLog(run_dir / "progress.log", log)
    ok = False
    try:
        t0 = time.perf_counter()
        trained = trainer.train(cfg, log=progress)
        sw = {k: v for k, v in versions().items() if k != "platform"}
        reports = {k: v for k, v in trained.reports.items() if k != "timings_s"}
        json_path = trainer.save_checkpoint(
            checkpoint, trained.arrays, trained.scalars, 1e-3, ReferenceModel(),
            {"command": command, "seed": cfg.seed, "training": cfg.to_dict(), **reports,
             "versions": sw})
        timings = {**trained.reports["timings_s"], "total_s": time.perf_counter() - t0,
                   "cpu_s": time.process_time()}
        progress(f"wrote {json_path} ({timings['total_s']:.0f} s, {timings['cpu_s']:.0f} s of "
                 f"CPU in this process); scalars " + ", ".join(
                     f"{k}={v:.4g}" for k, v in trained.scalars.items()))
        summary = {"checkpoint": str(json_path), "command": command, "timings_s": timings,
                   "scalars": trained.scalars, **reports}
        if check:
            from armsim.metrics import format_cell

            table = held_out_check(json_path)
            summary["held_out"] = table
            for name, row in table.items():
                progress(f"held-out check (scoreboard test seeds, nominal, 0-1.5 kg): {name}: "
                         f"ReferenceModelMSE {format_cell(row['ReferenceModelMSE'])} rad^2, "
                         f"HoldOffset {format_cell(row['HoldOffset'])} rad, PeakCurrent "
                         f"{format_cell(row['PeakCurrent'])} A")
        atomic_write_json(run_dir / "training.json", manifest(cfg.to_dict(), **summary))
        ok = True
        return summary
    finally:
        progress.close(ok)
