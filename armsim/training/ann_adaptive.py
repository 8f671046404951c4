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
4. selection by ``ann``'s gate (``armsim.training.population.select``: steps from rest
   and random steps on the selection seeds at 0-2 kg, friction x1/x2, resistance x1/x1.3,
   rejected for a limit cycle or a wrong-way kick) on the final mean, then on it with its
   adaptation rates (:data:`SLOWED`) halved, up to :data:`FALLBACK_HALVINGS` times (the gate
   rejected every generation's mean of a wider search, and this search's mean with the
   weights' rate alone cut 8-fold: fast weight and payload laws limit-cycle at 2 kg).

``ann``'s network and scalars are taken from its checkpoint unchanged (made by its own
command), so that ``adapt=False`` is ``ann``.

Options for a robust form (``AnnAdaptiveTrainConfig``), as ``ann``'s: ``cases="robust"``, the rates
tuned on the tuning cases on the training structures (``armsim.training.cases.robust_cases``)
scored by ``robust_loss``; ``max_ms``, the tuners' margin constraint on the law at a hold
(``armsim.training.loop_laws``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from armsim.errors import TrainingError, UserError
from armsim.metrics import WRONG_WAY_MIN_RAD
from armsim.quantity import SEED, check, declare
from armsim.randomization import CaseDistribution, draw
from armsim.training import ann as ann_training
from armsim.training.cases import (
    SELECTION_SEEDS,
    TUNING_CASES,
    refuse_test_seeds,
    robust_cases,
)
from armsim.training.population import GATE_HOLD_S, GATE_PAYLOADS_KG, PopulationObjective, select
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
        cases: ``"randomized"`` (``tuning`` as drawn) or ``"robust"`` (``tuning`` on the
            training structures, scored by ``robust_loss``).
        max_ms: the margin constraint on the law (None: none).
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
    gate_hold_s: float = declare(GATE_HOLD_S, quantity=ann_training.GATE_HOLD)
    gate_seeds: tuple[int, ...] = declare(SELECTION_SEEDS, quantity=ann_training.GATE_SEEDS)
    cases: str = "randomized"
    max_ms: float | None = None

    def __post_init__(self) -> None:
        check(self, "adaptive neural training")
        if self.cases not in ("randomized", "robust"):
            raise UserError(f"adaptive neural training: cases must be randomized or robust, "
                            f"got {self.cases!r}")
        if self.max_ms is not None and not (isinstance(self.max_ms, int | float)
                                            and 1.0 < self.max_ms < math.inf):
            raise UserError(f"adaptive neural training: max_ms must be a number above 1, got "
                            f"{self.max_ms!r}")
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
    weighted = phi * weight[:, None]  # once (about 250 MB at the shipped sample count)
    a = weighted.T @ phi + cfg.ridge * weight.sum() * np.eye(phi.shape[1])
    theta0 = np.linalg.solve(a, weighted.T @ residual)
    del weighted
    after = residual - phi @ theta0

    def rms(v, sel=slice(None)):
        return float(np.sqrt(np.mean(v[sel] ** 2)))

    slow = np.abs(w) < 0.03
    return theta0, {"samples": len(Y), "rms_before_v": rms(residual),
                    "rms_after_v": rms(after), "slow_rms_before_v": rms(residual, slow),
                    "slow_rms_after_v": rms(after, slow),
                    "theta0_norm": float(np.linalg.norm(theta0))}


# -- 3. the rates --------------------------------------------------------------------------------
class AdaptiveLaw:
    """ann-adaptive's controller factory in the search (``armsim.training.population``):
    the adaptive law on ``net``, ``scalars`` and ``theta0`` with the searched rates per arm
    and ``fixed``; called with ``per_arm`` None (the gate's form), every arm has the rates
    of ``rates``."""

    def __init__(self, net: InverseDynamicsNet, scalars: dict, theta0: np.ndarray, fixed: dict,
                 control_dt_s: float = 1e-3, supply_voltage_v: float = 24.0,
                 rates: dict | None = None) -> None:
        self.net, self.scalars, self.theta0, self.fixed = net, scalars, theta0, dict(fixed)
        self.control_dt_s, self.supply_voltage_v = control_dt_s, supply_voltage_v
        self.rates = rates or {}

    def __call__(self, per_arm: dict | int, n_arms: int | None = None
                 ) -> AdaptiveNeuralController:
        if n_arms is None:  # the gate: factory(n_arms)
            per_arm, n_arms = self.rates, per_arm
        return AdaptiveNeuralController(self.net, self.scalars, {**per_arm, **self.fixed},
                                        self.theta0, self.control_dt_s, self.supply_voltage_v,
                                        n_arms=n_arms)


def tune_adaptation(net: InverseDynamicsNet, scalars: dict, theta0: np.ndarray,
                    cfg: AnnAdaptiveTrainConfig, log: Callable[[str], None] = print,
                    executor=None, shards: int = 1, plant: tuple = (None, None, None)
                    ) -> tuple[dict, list[dict]]:
    """CMA-ES over the rates of ``ADAPTIVE`` (the module docstring), each generation in
    ``shards`` plants run by ``executor`` (``armsim.training.population``); returns the
    final mean and the history (each generation's mean, best and median loss). ``plant``:
    (arm, motor, sim), None for the datasheet's (1 ms)."""
    robust = cfg.cases == "robust"
    arm, motor, sim = plant
    cases = (robust_cases(arm, motor, config=sim, dist=cfg.tuning) if robust else
             draw(cfg.tuning, arm, motor, config=sim))
    factory = AdaptiveLaw(net, scalars, theta0, cfg.fixed, cases.config.control_dt_s,
                          cases.motors[0].supply_voltage_v)
    objective = PopulationObjective(ann_training.tuning_problem(cases, factory, ADAPTIVE,
                                                                robust), shards, executor)
    penalty, _ = ann_training.margin_screen(factory, "ann-adaptive", ADAPTIVE,
                                            cases.config.control_dt_s, cfg.max_ms, arm, motor)
    return ann_training.cma_search(ann_training.mean_loss(objective, penalty), ADAPTIVE, BOUNDS,
                                   START, cfg, log)


# -- all of it ---------------------------------------------------------------------------------
@dataclass
class Trained:
    arrays: dict
    scalars: dict
    theta0: np.ndarray
    adaptive: dict
    reports: dict


def train(cfg: AnnAdaptiveTrainConfig, log: Callable[[str], None] = print,
          plant: tuple = (None, None, None), gate_payloads_kg=GATE_PAYLOADS_KG,
          gate_kick_rad: float = WRONG_WAY_MIN_RAD, gate_required: bool = True,
          executor=None, shards: int = 1) -> Trained:
    """The four stages (module docstring); ``log`` gets one line per step of progress; each
    CMA-ES generation in ``shards`` plants, run by ``executor`` (``armsim.executors``; None:
    here; ``armsim.training.population``). ``plant``: (arm, motor, sim), None for the
    datasheet's (1 ms); ``gate_payloads_kg``, ``gate_kick_rad``: the gate's payloads and
    wrong-way-kick bar; ``gate_required`` False: with no candidate passing, the final mean is
    kept (its verdict in the reports).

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
    X, Y, ident = ann_training.collect_identification(ident_cfg, plant[0], plant[1], log=log,
                                                      sim=plant[2])
    timings["identification_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    theta0, prior = fit_prior(X, Y, net, cfg)
    log(f"stage 2/4: prior weights on {len(Y)} samples: RMS {prior['rms_before_v'] * 1e3:.1f}"
        f" -> {prior['rms_after_v'] * 1e3:.1f} mV (slower than 0.03 rad/s: "
        f"{prior['slow_rms_before_v'] * 1e3:.1f} -> {prior['slow_rms_after_v'] * 1e3:.1f} mV)"
        f", |theta0| {prior['theta0_norm']:.3f}")
    timings["prior_s"] = time.perf_counter() - t1
    log(f"stage 3/4: CMA-ES over {', '.join(ADAPTIVE)} with the adaptation in the batched "
        f"loop, {cfg.cases} cases" + ("" if cfg.max_ms is None else f", Ms <= {cfg.max_ms:g}")
        + f" ({cfg.generations} generations x {cfg.popsize} candidates x "
        f"{cfg.tuning.n_cases} cases)")
    t2 = time.perf_counter()
    final, history = tune_adaptation(net, scalars, theta0, cfg, log, executor, shards, plant)
    timings["tuning_s"] = time.perf_counter() - t2
    log("stage 4/4: selection gate (ann's: the scoreboard's limit-cycle and wrong-way-kick "
        "detectors)")
    t3 = time.perf_counter()
    candidates = [("final mean", final)] + [
        (f"final mean, adaptation rates / {2 ** k}",
         {**final, **{r: final[r] / 2 ** k for r in SLOWED}})
        for k in range(1, FALLBACK_HALVINGS + 1)]
    arm, motor, sim = plant
    dt = 1e-3 if sim is None else sim.control_dt_s
    volts = 24.0 if motor is None else motor.supply_voltage_v
    _, screen = ann_training.margin_screen(
        AdaptiveLaw(net, scalars, theta0, cfg.fixed, dt, volts), "ann-adaptive", ADAPTIVE, dt,
        cfg.max_ms, arm, motor)
    chosen, gates = select(
        candidates,
        lambda rates: AdaptiveLaw(net, scalars, theta0, cfg.fixed, dt, volts, rates=rates),
        arm, motor, hold_s=cfg.gate_hold_s, seeds=cfg.gate_seeds, log=log, screen=screen,
        max_ms=cfg.max_ms, control_dt_s=dt, payloads_kg=gate_payloads_kg,
        kick_bar_rad=gate_kick_rad)
    timings["gate_s"] = time.perf_counter() - t3
    if chosen is None and not gate_required:
        chosen = candidates[0][1]
        log("gate: no candidate passed; the final mean is kept (the gate is advisory here)")
    if chosen is None:
        raise TrainingError("no candidate passed the selection gate (limit cycle or "
                            "wrong-way kick); no checkpoint written")
    base = {k: base_meta[k] for k in ("command", "weights_sha256") if k in base_meta}
    where = "controllers/ann/checkpoints/default.json" if cfg.base is None else str(cfg.base)
    reports = {"base": {"checkpoint": where, **base}, "identification": ident,
               "prior": prior, "tuning_history": history, "gate": gates, "timings_s": timings}
    if shards != 1:  # the shipped checkpoint's layout, 1, is not written (its bytes stay)
        reports["plants_per_generation"] = shards
    return Trained(dict(net.arrays), scalars, theta0, {**chosen, **cfg.fixed}, reports)
