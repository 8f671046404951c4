"""Training the adaptive neural controller ``ann-adaptive`` (``armsim train ann-adaptive``), in
four seeded stages on ``ann``'s trained network, bit for bit on the same software
(docs/adaptive.md):

1. identification data (``armsim.training.ann.collect_identification``) of the datasheet plant
   at payloads 0-1.5 kg, slow samples included (the network was fitted without them);
2. the prior weights theta0 (:func:`fit_prior`): weighted ridge least squares of what the
   network misses, V - f0 - p f1, on the basis phi (``controllers.ann_adaptive.policy``);
3. the adaptive layer's rates (:func:`tune_adaptation`) by CMA-ES (``cmaes``, seeded, on the
   unit box of :data:`BOUNDS`) with the adaptation running in the batched loop on
   ``TUNING_CASES`` (the randomised plants ``ann``'s scalars were tuned on), scored by
   ``tracking_loss``;
4. selection by ``ann``'s gate (``armsim.training.ann.gate``, ``random_gate``: steps from rest
   and random steps on the selection seeds at 0-2 kg, friction x1/x2, resistance x1/x1.3,
   rejected for a limit cycle or a wrong-way kick) on the final mean, then on it with its
   adaptation rates (:data:`SLOWED`) halved, up to :data:`FALLBACK_HALVINGS` times (the gate
   rejected every generation's mean of a wider search, and this search's mean with the
   weights' rate alone cut 8-fold: fast weight and payload laws limit-cycle at 2 kg).

``ann``'s network and scalars are taken from its checkpoint unchanged (made by its own
command), so that ``adapt=False`` is ``ann``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from armsim.errors import TrainingError, UserError
from armsim.evaluate import evaluate, model_outputs
from armsim.quantity import SEED, check, declare
from armsim.randomization import CaseDistribution, draw
from armsim.reference_model import ReferenceModel
from armsim.training import ann as ann_training
from armsim.training.cases import SELECTION_SEEDS, TUNING_CASES, refuse_test_seeds, tracking_loss
from controllers.ann import DEFAULT_CHECKPOINT as ANN_CHECKPOINT
from controllers.ann.checkpoint import read_checkpoint as read_ann
from controllers.ann.network import InverseDynamicsNet, features
from controllers.ann_adaptive.policy import (
    ADAPTIVE,
    ADAPTIVE_FIXED,
    AdaptiveNeuralController,
    basis_size,
)

# The identification of the prior: the datasheet plant (friction and resistance x1), no noise
PRIOR_CASES = CaseDistribution(n_cases=48, max_switches=2, hold_s=(0.3, 6.0),
                               level_rad=(-0.8, 0.8), friction_factor=(1.0, 1.0),
                               resistance_factor=(1.0, 1.0), noise_std_rad=(0.0, 0.0),
                               noise_free_fraction=1.0, seed=4242)
# CMA-ES search box of the adaptive rates: (low, high, log scale)
# (gamma_theta below 3 /s: at 10 /s the gate found limit cycles at 1.5-2 kg)
BOUNDS = {"gamma_theta": (0.1, 3.0, True), "integral_share": (0.0, 2.0, False),
          "leak_per_s": (1e-3, 1.0, True), "noise_exponent": (0.0, 6.0, False),
          "gamma_i_moving": (1.0, 300.0, True), "gamma_e_adaptive": (0.0, 100.0, False)}
START = {"gamma_theta": 1.0, "integral_share": 0.1, "leak_per_s": 0.01, "noise_exponent": 2.0,
         "gamma_i_moving": 50.0, "gamma_e_adaptive": 77.0}
FALLBACK_HALVINGS = 3  # the gate's fallbacks: the final mean with the SLOWED rates / 2, 4, 8
SLOWED = ("gamma_theta", "gamma_i_moving", "gamma_e_adaptive")


@dataclass(frozen=True)
class AnnAdaptiveTrainConfig:
    """One training run (defaults: the shipped checkpoint's).

    Attributes:
        seed: shifts the identification draw and seeds the CMA-ES.
        base: ``ann``'s checkpoint (network and scalars; None: its shipped one).
        ident: the prior's identification cases (``seed`` added to its seed).
        stride: keep every ``stride``-th step of the identification runs.
        min_speed_rad_s: samples slower than this are dropped.
        rest_speed_rad_s, rest_weight: samples slower than this weigh ``rest_weight`` in the
            prior's fit (at rest the gear holds a range of voltages).
        ridge: the prior's ridge, relative to the summed weights (V^2 per unit of theta^2).
        tuning: the cases the rates are tuned on.
        generations, popsize, step: the CMA-ES (step: its initial sigma in the unit box).
        fixed: the adaptive layer's fixed settings (``ADAPTIVE_FIXED``).
        gate_hold_s, gate_seeds: ``ann``'s selection gate (seeds: its random-step part; empty:
            skip it).
    """

    seed: int = declare(0, quantity=SEED.with_(
        help="shifts the identification draw; seeds the CMA-ES"))
    base: str | None = None
    ident: CaseDistribution = PRIOR_CASES
    stride: int = declare(2, bounds=(1, 10**6), help="keep every STRIDE-th step")
    min_speed_rad_s: float = declare(1e-4, unit="rad/s", bounds=(0, math.inf), low_open=True,
                                     help="slower samples are dropped")
    rest_speed_rad_s: float = declare(1e-3, unit="rad/s", bounds=(0, math.inf),
                                      low_open=True, help="slower samples are at rest")
    rest_weight: float = declare(0.1, bounds=(0, math.inf), low_open=True,
                                 help="weight of a sample at rest in the prior's fit")
    ridge: float = declare(1e-6, bounds=(0, math.inf), low_open=True,
                           help="the prior's ridge, relative to the summed weights")
    tuning: CaseDistribution = TUNING_CASES
    generations: int = declare(6, quantity=ann_training.GENERATIONS)
    popsize: int = declare(8, quantity=ann_training.POPSIZE)
    step: float = declare(0.25, bounds=(0, math.inf), low_open=True,
                          help="CMA-ES initial sigma in the unit box")
    fixed: dict = field(default_factory=lambda: dict(ADAPTIVE_FIXED))
    gate_hold_s: float = declare(ann_training.GATE_HOLD_S, quantity=ann_training.GATE_HOLD)
    gate_seeds: tuple[int, ...] = declare(SELECTION_SEEDS, quantity=ann_training.GATE_SEEDS)

    def __post_init__(self) -> None:
        check(self, "adaptive neural training")
        if set(self.fixed) != set(ADAPTIVE_FIXED):
            raise UserError(f"adaptive neural training: fixed must set "
                            f"{', '.join(ADAPTIVE_FIXED)}")
        refuse_test_seeds(self.gate_seeds, "adaptive neural training: gate_seeds")

    @property
    def ident_cases(self) -> CaseDistribution:
        return replace(self.ident, seed=self.ident.seed + self.seed)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ident"], d["tuning"] = self.ident.to_dict(), self.tuning.to_dict()
        return d


def load_base(path: str | Path | None) -> tuple[InverseDynamicsNet, dict, dict]:
    """``ann``'s network, scalars and metadata from its checkpoint (None: the shipped one; its
    CheckpointError, a UserError, for a bad one)."""
    meta, net, _ = read_ann(ANN_CHECKPOINT if path is None else path)
    return net, dict(meta["scalars"]), meta


# -- 1 and 2. the prior ------------------------------------------------------------------------
def basis_rows(net: InverseDynamicsNet, angle_rad, velocity_rad_s, acceleration_rad_s2,
               sign_speed_rad_s: float) -> np.ndarray:
    """phi (N, K) at the given states: the law's basis (``AdaptiveNeuralController.basis``)."""
    probe = AdaptiveNeuralController(net, _probe_scalars(), {**START, **ADAPTIVE_FIXED,
                                                             "sign_speed_rad_s":
                                                             sign_speed_rad_s},
                                     np.zeros(basis_size(net.hidden)), 1e-3, 24.0)
    return probe.basis(angle_rad, velocity_rad_s, acceleration_rad_s2)


def _probe_scalars() -> dict:
    from controllers.ann.policy import FIXED

    return {**ann_training.START, **FIXED}


def fit_prior(X: np.ndarray, Y: np.ndarray, net: InverseDynamicsNet, cfg: AnnAdaptiveTrainConfig
              ) -> tuple[np.ndarray, dict]:
    """theta0 (K,): weighted ridge least squares of V - f0 - p f1 on phi (the module
    docstring), and a report (RMS before and after, V)."""
    th, w, acc, p = X[:, 0], X[:, 1], X[:, 2], X[:, 3]
    f0, f1 = net.parts(features(th, w, acc))
    residual = Y - f0 - p * f1
    phi = basis_rows(net, th, w, acc, float(cfg.fixed["sign_speed_rad_s"]))
    weight = np.where(np.abs(w) > cfg.rest_speed_rad_s, 1.0, cfg.rest_weight)
    a = (phi * weight[:, None]).T @ phi + cfg.ridge * weight.sum() * np.eye(phi.shape[1])
    theta0 = np.linalg.solve(a, (phi * weight[:, None]).T @ residual)
    after = residual - phi @ theta0

    def rms(v, sel=slice(None)):
        return float(np.sqrt(np.mean(v[sel] ** 2)))

    slow = np.abs(w) < 0.03
    return theta0, {"samples": len(Y), "rms_before_v": rms(residual),
                    "rms_after_v": rms(after), "slow_rms_before_v": rms(residual, slow),
                    "slow_rms_after_v": rms(after, slow),
                    "theta0_norm": float(np.linalg.norm(theta0))}


# -- 3. the rates --------------------------------------------------------------------------------
class TuningObjective:
    """The loss of candidate rates on the tuning cases, a whole population per batched plant
    run (the plant built once)."""

    def __init__(self, net: InverseDynamicsNet, scalars: dict, theta0: np.ndarray,
                 cfg: AnnAdaptiveTrainConfig, popsize: int) -> None:
        self.net, self.scalars, self.theta0, self.cfg = net, scalars, theta0, cfg
        self.popsize = popsize
        self.cases = draw(cfg.tuning)
        self.all = self.cases.tiled(popsize)
        self.plant = self.all.plant(islands=True)
        self.y_model = model_outputs(self.all, ReferenceModel())

    def __call__(self, rates: np.ndarray) -> np.ndarray:
        n = self.cases.n
        per_arm = {k: np.repeat(rates[:, j], n) for j, k in enumerate(ADAPTIVE)}
        ctrl = AdaptiveNeuralController(
            self.net, self.scalars, {**per_arm, **self.cfg.fixed}, self.theta0,
            self.all.config.control_dt_s, self.plant.motors[0].supply_voltage_v,
            n_arms=self.all.n)
        ev = evaluate(ctrl, self.all, self.plant, y_model=self.y_model, metrics=False)
        loss = tracking_loss(self.all, ev.trajectory, self.y_model)["loss"]
        return loss.reshape(self.popsize, n).mean(axis=1)


def tune_adaptation(net: InverseDynamicsNet, scalars: dict, theta0: np.ndarray,
                    cfg: AnnAdaptiveTrainConfig, log: Callable[[str], None] = print
                    ) -> tuple[dict, list[dict]]:
    """CMA-ES over the rates of ``ADAPTIVE`` (the module docstring); returns the final mean and
    the history (each generation's mean, best and median loss)."""
    return ann_training.cma_search(TuningObjective(net, scalars, theta0, cfg, cfg.popsize),
                                   ADAPTIVE, BOUNDS, START, cfg, log)


# -- 4. selection ----------------------------------------------------------------------------
def selection(net: InverseDynamicsNet, scalars: dict, theta0: np.ndarray, rates: dict,
              cfg: AnnAdaptiveTrainConfig) -> dict:
    """``ann``'s gate on the adaptive controller of ``rates``: ``{"pass", "limit_cycles",
    "worst_kick_rad"[, "random_step_limit_cycles", "random_step_cases"]}``."""
    adaptive = {**rates, **cfg.fixed}

    def controller(n: int) -> AdaptiveNeuralController:
        return AdaptiveNeuralController(net, scalars, adaptive, theta0, 1e-3, 24.0, n_arms=n)

    n_steps = len(ann_training.GATE_FRICTION) * len(ann_training.GATE_PAYLOADS_KG)
    g = ann_training.gate(None, {}, controller=controller(n_steps), hold_s=cfg.gate_hold_s)
    out = {k: g[k] for k in ("pass", "limit_cycles", "worst_kick_rad")}
    if g["pass"] and cfg.gate_seeds:
        n = n_steps * len(ann_training.GATE_RESISTANCE) * len(cfg.gate_seeds)
        rg = ann_training.random_gate(None, {}, seeds=cfg.gate_seeds, controller=controller(n))
        out.update({"pass": rg["pass"], "random_step_limit_cycles": rg["limit_cycles"],
                    "random_step_cases": len(rg["cases"])})
    return out


# -- all of it ---------------------------------------------------------------------------------
@dataclass
class Trained:
    arrays: dict
    scalars: dict
    theta0: np.ndarray
    adaptive: dict
    reports: dict


def train(cfg: AnnAdaptiveTrainConfig, log: Callable[[str], None] = print) -> Trained:
    """The four stages (module docstring); ``log`` gets one line per step of progress.

    Raises:
        TrainingError: no candidate passed the selection gate (no checkpoint should be
            written).
        UserError: a bad base checkpoint.
    """
    timings = {}
    t0 = time.perf_counter()
    net, scalars, base_meta = load_base(cfg.base)
    log("stage 1/4: identification data of the datasheet plant (slow samples included)")
    ident_cfg = replace(ann_training.AnnTrainConfig(), ident=cfg.ident_cases, seed=0,
                        stride=cfg.stride, min_speed_rad_s=cfg.min_speed_rad_s)
    X, Y, ident = ann_training.collect_identification(ident_cfg, log=log)
    timings["identification_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    theta0, prior = fit_prior(X, Y, net, cfg)
    log(f"stage 2/4: prior weights on {len(Y)} samples: RMS {prior['rms_before_v'] * 1e3:.1f}"
        f" -> {prior['rms_after_v'] * 1e3:.1f} mV (slower than 0.03 rad/s: "
        f"{prior['slow_rms_before_v'] * 1e3:.1f} -> {prior['slow_rms_after_v'] * 1e3:.1f} mV)"
        f", |theta0| {prior['theta0_norm']:.3f}")
    timings["prior_s"] = time.perf_counter() - t1
    log(f"stage 3/4: CMA-ES over {', '.join(ADAPTIVE)} with the adaptation in the batched "
        f"loop ({cfg.generations} generations x {cfg.popsize} candidates x "
        f"{cfg.tuning.n_cases} cases)")
    t2 = time.perf_counter()
    final, history = tune_adaptation(net, scalars, theta0, cfg, log)
    timings["tuning_s"] = time.perf_counter() - t2
    log("stage 4/4: selection gate (ann's: the scoreboard's limit-cycle and wrong-way-kick "
        "detectors)")
    t3 = time.perf_counter()
    candidates = [("final mean", final)] + [
        (f"final mean, adaptation rates / {2 ** k}",
         {**final, **{r: final[r] / 2 ** k for r in SLOWED}})
        for k in range(1, FALLBACK_HALVINGS + 1)]
    chosen, gates = None, []
    for name, rates in candidates:
        entry = {"candidate": name, **selection(net, scalars, theta0, rates, cfg)}
        gates.append(entry)
        log(f"gate: {name}: steps from rest: {entry['limit_cycles']} limit cycles, worst kick "
            f"{entry['worst_kick_rad'] * 1e3:.3f} mrad"
            + (f"; random steps: {entry['random_step_limit_cycles']} limit cycles in "
               f"{entry['random_step_cases']} cases" if "random_step_cases" in entry else "")
            + f" -> {'pass' if entry['pass'] else 'reject'}")
        if entry["pass"]:
            chosen = rates
            break
    timings["gate_s"] = time.perf_counter() - t3
    if chosen is None:
        raise TrainingError("no candidate passed the selection gate (limit cycle or "
                            "wrong-way kick); no checkpoint written")
    base = {k: base_meta[k] for k in ("command", "weights_sha256") if k in base_meta}
    where = "controllers/ann/checkpoints/default.json" if cfg.base is None else str(cfg.base)
    reports = {"base": {"checkpoint": where, **base}, "identification": ident,
               "prior": prior, "tuning_history": history, "gate": gates, "timings_s": timings}
    return Trained(dict(net.arrays), scalars, theta0, {**chosen, **cfg.fixed}, reports)
