"""Training runs of the study's ANN (``ann-mrc``): the steps of its trainer, with
progress, reports, loss plots and a check in the MuJoCo loop, written into a run folder.

The trainer is the module the registry names for the controller (``registry.trainer``), so
this layer reaches the ANN's training code the way it reaches every controller: by name.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from armsim.experiments import registry
from armsim.experiments.results import manifest, provenance
from armsim.experiments.scoreboard import STUDY_ANN
from armsim.io import atomic_savefig, atomic_write_json
from armsim.metrics import tracking_metrics
from armsim.params import ArmParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference

CHECK_PAYLOAD_KG = 0.5
CHECK_REFERENCE_SEED = 12345  # not a training seed
CHECK_DURATION_S = 20.0


def plot_losses(plant_report: dict, ctrl_report: dict, path: Path) -> None:
    """Loss curves of both networks, one PNG, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    h = plant_report["history"]
    ax[0].semilogy(h["epoch"], h["train_loss"], label="train")
    ax[0].semilogy(h["epoch"], h["val_loss"], label="validation")
    n1 = h["phase"].count("one-step")
    if 0 < n1 < len(h["epoch"]):
        ax[0].axvline(n1 + 0.5, color="gray", ls=":", lw=1)
    ax[0].set_title("plant model (one-step, then free-run loss)")
    h = ctrl_report["history"]
    ax[1].semilogy(h["epoch"], h["train_loss"], label="train")
    ax[1].semilogy(h["epoch"], h["val_loss"], label="validation")
    ax[1].set_title("controller: MSE to the reference model (rad$^2$)")
    for a in ax:
        a.set_xlabel("epoch")
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def mujoco_comparison(checkpoint: Path, arm: ArmParams | None = None, motor=None,
                      payload_kg: float = CHECK_PAYLOAD_KG, seed: int = CHECK_REFERENCE_SEED,
                      duration_s: float = CHECK_DURATION_S) -> dict:
    """ReferenceModelMSE in the MuJoCo loop (1 ms control calls) of a checkpoint's controller
    and of the study-gain PID, on ``RandomStepsReference(seed)`` at one payload."""
    arm = replace(arm or ArmParams(), payload_kg=payload_kg)
    plant = Plant(arm, motor, config=SimConfig(duration_s=duration_s))
    supply = plant.motors[0].supply_voltage_v
    ref = RandomStepsReference(seed=seed)
    out = {"payload_kg": payload_kg, "reference": ref.describe(), "duration_s": duration_s}
    controllers = {
        "ann": registry.make_controller(STUDY_ANN, 1e-3, supply,
                                        options={"checkpoint": str(checkpoint)}),
        "pid": registry.make_controller("pid", 1e-3, supply)}
    for name, c in controllers.items():
        tr = plant.run(c, ref)
        rm = getattr(c, "reference_model", None)
        ym = (rm or ReferenceModel()).simulate(tr.reference_rad, plant.config.physics_dt_s)
        m = tracking_metrics(tr.time_s, tr.reference_rad, tr.angle_rad, tr.voltage_v,
                             tr.current_a, ym, current_limit_a=plant.motors[0].current_limit_a)
        out[name] = {k: m[k] for k in ("ReferenceModelMSE", "MSE", "SteadyStateError",
                                       "Overshoot", "PeakVoltage", "PeakCurrent")}
    return out


def run_training(cfg, checkpoint: Path, run_dir: Path, progress: bool = True, log=print,
                 controller: str = STUDY_ANN) -> dict:
    """Data, plant model, controller; writes the dataset, reports and the checkpoint.

    Args:
        cfg: the trainer's configuration (``TrainConfig`` of ``controllers.ann.train``).
        checkpoint: checkpoint path (``NAME.json``).
        run_dir: folder for the dataset, loss histories and the loss-curve PNG.
        progress: tqdm bars.
        log: where one-line messages go.
        controller: the registered controller whose trainer runs.

    Returns:
        The summary also written to ``run_dir/training.json``.
    """
    trainer = registry.trainer(controller)
    t0 = time.perf_counter()
    run_dir.mkdir(parents=True, exist_ok=True)
    plant, plant_report, ds = trainer.identify_plant(cfg, run_dir, progress, log,
                                                     provenance=provenance())
    t_plant = time.perf_counter() - t0
    ctrl, ctrl_report = trainer.train_controller(plant, cfg, progress=progress)
    h = ctrl_report["history"]
    log(f"controller: train loss {h['train_loss'][0]:.3g} -> {h['train_loss'][-1]:.3g}, "
        f"validation {h['val_loss'][0]:.3g} -> best {ctrl_report['best_val_loss']:.3g} "
        f"(epoch {ctrl_report['best_epoch']}) rad^2 ({time.perf_counter() - t0 - t_plant:.1f} s)")
    t_ctrl = time.perf_counter() - t0 - t_plant
    json_path = trainer.save_trained(checkpoint, cfg, ctrl, plant, plant_report, ctrl_report,
                                     ds, provenance=provenance())
    check = mujoco_comparison(json_path, cfg.arm, cfg.motor)
    log(f"MuJoCo check (payload {CHECK_PAYLOAD_KG} kg, RandomStepsReference(seed="
        f"{CHECK_REFERENCE_SEED}), {CHECK_DURATION_S:g} s): ReferenceModelMSE ANN "
        f"{check['ann']['ReferenceModelMSE']:.3g}, PID {check['pid']['ReferenceModelMSE']:.3g}"
        f" rad^2")
    total = time.perf_counter() - t0
    summary = {"checkpoint": str(json_path), "dataset": str(run_dir / "dataset.npz"),
               "timing_s": {"data_and_plant": t_plant, "controller": t_ctrl, "total": total},
               "dataset_summary": ds, "plant_validation": plant_report["validation"],
               "controller_best_val_loss": ctrl_report["best_val_loss"],
               "mujoco_check": check}
    atomic_write_json(run_dir / "losses.json", {"plant": plant_report, "controller": ctrl_report})
    plot_losses(plant_report, ctrl_report, run_dir / "losses.png")
    atomic_write_json(run_dir / "training.json", manifest(cfg.to_dict(), **summary))
    log(f"wrote {json_path} and reports in {run_dir} ({total:.0f} s)")
    return summary
