"""Model-reference training of the neural controller, the way MATLAB's neural "model reference
control" does it: identify the plant with a NARX network, freeze it, chain the controller
network in front of it into one recurrent network, and train the controller by
backpropagation through time so that the plant model's output follows the reference model's
output on random step references.

Choices for this plant (documented in ``AnnMrcTrainConfig``):

* Sample time 20 ms. The motor and arm's mechanical time constant J/B is about 19 ms at
  0.5 kg (the electrical one 0.27 ms is far below a sample, so the current is quasi-static);
  the reference model (wn = 3 rad/s) rises in about 1 s, i.e. 50 samples. A shorter sample
  time costs BPTT length for no gain in following a 0.5 Hz model; a longer one (MATLAB's
  50 ms) is 2.6 mechanical time constants, and the loop then acts on stale speed.
* Random step references uniform in +-0.8 rad (a margin on the study's +-0.7), held 0.2-3 s,
  each sequence starting at rest hanging down, with a payload per sequence uniform in the
  payload range. The plant model takes the payload as an input; the controller does not see
  it, so it must follow the model at any payload in the range (it has no integrator, so a
  payload-dependent gravity error of a few mrad remains).
* Controller delays as MATLAB's example: 2 references, 2 plant outputs, 1 past command.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from armsim.params import ArmParams, MotorParams
from armsim.quantity import PAYLOAD_MASS, SEED, check, declare
from armsim.reference_model import ReferenceModel
from armsim.training.ann_mrc.bptt import train_controllers
from armsim.training.ann_mrc.data import (
    ExcitationConfig,
    collect_dataset,
    dataset_summary,
    save_dataset,
)
from armsim.training.ann_mrc.narx import NarxPlant, PlantConfig, frozen_plant, train_plant
from armsim.training.ann_mrc.net import ControllerNet, input_matrix
from controllers.ann_mrc.checkpoint import save_checkpoint
from controllers.ann_mrc.policy import ACTIVATIONS


@dataclass(frozen=True)
class AnnMrcTrainConfig:
    """The whole default training: data, plant model, controller.

    Attributes:
        hidden: controller hidden units.
        activation: controller hidden activation ("sigmoid" as the study's equation 4).
        epochs: controller epochs (passes over the training references).
        sample_time_s: the controller's (and the data's) sample time (s).
        payload_range_kg: payloads of the data and of the controller's training sequences.
        seed: seeds numpy and torch; the same seed gives the same numbers.
        reference_delays, output_delays, control_delays: the controller's tapped delays.
        n_sequences: training reference sequences; ``batch_size`` of them per step.
        sequence_s: length of each sequence (s), i.e. the BPTT horizon.
        reference_range_rad: step levels uniform in +-this.
        hold_range_s: each level held uniform in this range (s).
        learning_rate: Adam's step size (cosine-decayed to a twentieth).
        grad_clip: clip on the gradient norm.
        n_validation: validation reference sequences (other seed).
        excitation, plant: the identification data and the plant model.
        arm, motor: the plant the controller is trained for (the data come from it; the
            network's output bound is the motor's supply).
    """

    hidden: int = declare(15, bounds=(1, 1000), help="controller hidden units")
    activation: str = "sigmoid"
    epochs: int = declare(500, bounds=(1, 100_000), help="controller epochs")
    sample_time_s: float = 0.02
    payload_range_kg: tuple[float, float] = declare(
        (0.0, 1.0), quantity=PAYLOAD_MASS.with_(help="payload range (LO, HI)"))
    seed: int = declare(0, quantity=SEED.with_(help="seed for numpy and torch"))
    reference_delays: int = declare(2, bounds=(1, 10**6), help="delayed references")
    output_delays: int = declare(2, bounds=(1, 10**6), help="delayed outputs")
    control_delays: int = declare(1, bounds=(0, 10**6), help="delayed controls")
    n_sequences: int = declare(256, bounds=(1, 100_000),
                               help="controller training reference sequences")
    batch_size: int = declare(256, bounds=(1, 100_000), help="sequences per step")
    sequence_s: float = 6.0
    reference_range_rad: float = declare(0.8, unit="rad", bounds=(0, math.inf), low_open=True,
                                         help="step levels uniform in +-this")
    hold_range_s: tuple[float, float] = (0.2, 3.0)
    learning_rate: float = declare(1e-2, bounds=(0, math.inf), low_open=True,
                                   help="Adam's step size")
    grad_clip: float = declare(1.0, bounds=(0, math.inf), low_open=True,
                               help="clip on the gradient norm")
    n_validation: int = declare(64, bounds=(1, 10**6), help="validation reference sequences")
    excitation: ExcitationConfig = field(default_factory=ExcitationConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    arm: ArmParams = field(default_factory=ArmParams)
    motor: MotorParams = field(default_factory=MotorParams)

    def __post_init__(self) -> None:
        check(self)
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}, got "
                             f"{self.activation!r}")
        lo, hi = self.payload_range_kg
        if not lo <= hi:
            raise ValueError(f"payload range must satisfy low <= high, got {lo} {hi}")
        if not (math.isfinite(self.sequence_s)
                and self.sequence_s >= 10 * self.sample_time_s):
            raise ValueError(f"sequence_s must be at least 10 samples, got {self.sequence_s!r}")
        if abs(self.excitation.sample_time_s - self.sample_time_s) > 1e-12:
            raise ValueError("the data's sample time must equal the controller's")

    @property
    def delays(self) -> tuple[int, int, int]:
        return (self.reference_delays, self.output_delays, self.control_delays)

    def to_dict(self) -> dict:
        return asdict(self)


def train_controller(plant: NarxPlant, cfg: AnnMrcTrainConfig, progress: bool = False
                     ) -> tuple[ControllerNet, dict]:
    """BPTT through the frozen plant model; returns the controller and its loss history.

    The loop is :func:`closed_loop`, its gradient written out by hand in numpy
    (``armsim.training.ann_mrc.bptt``, equal to torch's autograd to 1e-12); Adam with a cosine
    learning rate, the gradient norm clipped, the weights of the best validation epoch kept.
    """
    return train_controllers([plant], [cfg], progress)[0]


def identify_plant(cfg: AnnMrcTrainConfig, run_dir: Path | None, progress: bool = False,
                   log=print, provenance: dict | None = None) -> tuple[NarxPlant, dict, dict]:
    """Identification data and the NARX plant model. Returns (plant, plant report, dataset
    summary); with ``run_dir`` the dataset and its manifest (``provenance`` added) are written
    there."""
    exc = cfg.excitation
    t0 = time.perf_counter()
    data = collect_dataset(exc, arm=cfg.arm, motor=cfg.motor, progress=progress)
    t_data = time.perf_counter() - t0
    if run_dir is not None:
        ds = save_dataset(run_dir / "dataset.npz", data, exc, provenance)["dataset"]
    else:
        ds = dataset_summary(data)
    log(f"identification data: {ds['n_samples']} samples, angle range "
        f"[{ds['angle_range_rad'][0]:.3f}, {ds['angle_range_rad'][1]:.3f}] rad, payload "
        f"[{ds['payload_range_kg'][0]:.2f}, {ds['payload_range_kg'][1]:.2f}] kg "
        f"({t_data:.1f} s)")
    t0 = time.perf_counter()
    plant, plant_report = train_plant(data, cfg.plant, cfg.seed, progress=progress)
    t_plant = time.perf_counter() - t0
    v = plant_report["validation"]
    log(f"plant model (held-out): one-step RMSE {v['one_step_rmse_rad']:.2e} rad "
        f"(hold last angle {v['one_step_hold_rmse_rad']:.2e}); free run "
        f"{v['free_run_horizon_samples']} samples {v['free_run_rmse_rad']:.2e} rad "
        f"(hold {v['free_run_hold_rmse_rad']:.2e}) ({t_plant:.1f} s)")
    return plant, plant_report, ds


def save_trained(checkpoint: Path, cfg: AnnMrcTrainConfig, ctrl: ControllerNet, plant: NarxPlant,
                 plant_report: dict, ctrl_report: dict, ds: dict,
                 provenance: dict | None = None) -> Path:
    """Write the checkpoint (controller + frozen plant weights, metadata; ``provenance``:
    creation time, versions and commit, from the caller); returns its JSON."""
    arrays = {**ctrl.arrays(),
              **{f"plant.{k}": v.numpy() for k, v in plant.state_dict().items()}}
    meta = {
        **(provenance or {}), "config": cfg.to_dict(), "kind": "armsim-ann-checkpoint",
        "controller": {"hidden": cfg.hidden, "activation": cfg.activation,
                       "delays": {"reference": cfg.reference_delays,
                                  "output": cfg.output_delays, "control": cfg.control_delays},
                       "input_order": "r[k..k-nr+1], y[k..k-ny+1], u[k-1..k-nu] (rad, V)",
                       "input_matrix": input_matrix(cfg.delays, ctrl.supply_v).tolist(),
                       "output": "supply_voltage_v * tanh(w2 . act(W1 M x + b1) + b2)",
                       "supply_voltage_v": ctrl.supply_v},
        "plant": {"kind": "NARX, tanh hidden layer + linear bypass", **cfg.plant.to_dict(),
                  "inputs": "theta[k], theta diffs, u[k..k-nu+1], payload (standardised)",
                  "validation": plant_report["validation"]},
        "sample_time_s": cfg.sample_time_s,
        "reference_model": ReferenceModel().to_dict(),
        "payload_range_kg": list(cfg.payload_range_kg), "seed": cfg.seed,
        "dataset_sha256": ds["sha256"], "dataset": ds,
        "final_losses": {"controller_train": ctrl_report["history"]["train_loss"][-1],
                         "controller_val_best": ctrl_report["best_val_loss"],
                         "plant_train": plant_report["history"]["train_loss"][-1],
                         "plant_val": plant_report["history"]["val_loss"][-1]}}
    return save_checkpoint(checkpoint, arrays, meta)


def time_controller_epoch(cfg: AnnMrcTrainConfig | None = None) -> float:
    """Seconds for one controller-training epoch at ``cfg`` (default settings), with an
    untrained plant model of the default size (the cost does not depend on its weights)."""
    cfg = replace(cfg or AnnMrcTrainConfig(), epochs=1)
    untrained = NarxPlant(cfg.plant.hidden, cfg.plant.angle_delays, cfg.plant.voltage_delays)
    plant = frozen_plant(cfg.plant.to_dict(), untrained.double().state_dict())
    t0 = time.perf_counter()
    train_controller(plant, cfg)
    return time.perf_counter() - t0
