"""Training ``neural-fly`` (``armsim train neural-fly``) in four seeded stages, bit for bit on
the same software (docs/neural-fly.md), for any plant description (:class:`PlantDescription`:
the model's arm, motor and sensor, and the feedback's gains file):

1. **data** (:func:`collect`): randomised training plants around the description
   (``armsim.randomization.draw``: payload, friction, resistance, noise; each case on one of
   :data:`STRUCTURES`: rigid, flexible joints, a gear free play, a measurement delay, Stribeck
   friction), each case one *condition*; the controller runs with its learned part off and
   records what its own law measures at every sample: the filtered measured state x_f and the
   residual y_r = u_f - V_nom(x_f) (``controllers.neural_fly.policy``), so the features are
   fitted on the very signal the online law regresses;
2. **DAIML** (:func:`daiml`; O'Connell et al. 2022, Algorithm 1): the feature network phi
   (spectral-normalised tanh layers, torch, one thread), each step on a few conditions: the
   least-squares last layer a_c of condition c on one batch (ridge), the prediction loss of
   phi a_c on another batch of the same condition, minus alpha times the cross-entropy of a
   discriminator h that tries to tell the conditions apart from phi (domain-adversarial: phi
   should carry what is common to the conditions, a_c what differs); h is trained to
   minimise that cross-entropy every ``discriminator_every`` steps;
3. **prior** a0: the weighted ridge least squares of y_r on phi over all conditions;
4. **law** (:func:`select_law`): the composite law's tracking gain chosen among
   :data:`TRACKING_GAINS` on held-aside randomised training cases (``ROBUST_CASES``'s kind,
   another seed) by ``armsim.training.cases.robust_loss``; the lowest wins.

None of it sees a scoreboard reference seed or an unseen variant's value
(``tests/test_unseen.py`` checks :data:`STRUCTURES` against the unseen variants).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

import controllers.neural_fly as neural_fly_package
from armsim.errors import UserError
from armsim.evaluate import evaluate, model_outputs
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.quantity import SEED, Quantity, check, declare
from armsim.randomization import CaseDistribution
from armsim.reference_model import ReferenceModel
from armsim.training.cases import (
    ROBUST_CASES,
    TRAINING_STRUCTURES,
    robust_cases,
    robust_loss,
)
from controllers.neural_fly.policy import (
    N_INPUTS,
    N_KNOWN,
    Features,
    NeuralFlyController,
    inputs_of,
)
from controllers.registry import read_gains, shipped_gains

# The training plants' structures: the robust forms' (every one outside the scoreboard's
# unseen variants)
STRUCTURES = TRAINING_STRUCTURES
# Stribeck friction on every STRIBECK_EVERY-th case: static friction in this range (N*m)
STRIBECK_EVERY = 3
STRIBECK_STATIC_NM = (0.05, 0.2)
DATA_CASES = CaseDistribution(n_cases=36, duration_s=10.0, payload_kg=(0.0, 2.0),
                              max_switches=0, noise_std_rad=(0.0, 1e-3),
                              noise_free_fraction=0.5, seed=3636)
SELECTION_CASES = replace(ROBUST_CASES, seed=3737)
TRACKING_GAINS = (0.3, 1.0, 3.0)
PREDICTION_WEIGHTS_V2_S = (0.005, 0.02, 0.2)  # R0's candidates
DEFAULT_LAW = {"leak_per_s": 0.02, "q_per_s": 0.5, "r0_v2_s": 0.02, "p0": 5.0,
               "tracking_gain": 1.0, "noise_exponent": 2.0, "radius": 20.0,
               "adapt_speed_rad_s": 0.05, "filter_hz": 4.0,
               "model_rates": 0.0}
# The feedback it was made with: ctff-adaptive-structural's gains as tuned before that form
# was remade under a margin (controllers/neural_fly/feedback.json, its command inside)
DEFAULT_GAINS = "neural-fly-feedback"
FEEDBACK_FILE = Path(neural_fly_package.__file__).parent / "feedback.json"
CONDITIONS = Quantity("training conditions (randomised plants)", integer=True, low=2,
                      high=10_000)
POSITIVE = {"bounds": (0, math.inf), "low_open": True}


@dataclass(frozen=True)
class PlantDescription:
    """The plant a checkpoint is made for: its model (arm, motor, sensor: the training plants
    are randomised around them) and the feedback's gains file (a shipped name or a path to
    an ``armsim tune`` file for ``ctff-adaptive``)."""

    arm: ArmParams = field(default_factory=ArmParams)
    motor: MotorParams = field(default_factory=MotorParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    gains: str = DEFAULT_GAINS

    def feedback(self) -> dict:
        g = read_gains(FEEDBACK_FILE if self.gains == DEFAULT_GAINS else
                       shipped_gains().get(self.gains, self.gains))
        if g.controller != "ctff-adaptive":
            raise UserError(f"neural-fly: the gains file {self.gains} is for {g.controller}; "
                            f"it needs one for ctff-adaptive")
        return dict(g.options)


@dataclass(frozen=True)
class NeuralFlyTrainConfig:
    """One training run (defaults: the shipped checkpoint's).

    Attributes:
        seed: seeds torch and the batches (and shifts the data draw's seed).
        data: the training conditions' distribution. stride: keep every stride-th sample.
        skip_s: drop each case's first seconds (the filter settling).
        hidden: units per hidden layer; features: K - 1 (phi has a constant more).
        steps: DAIML steps; conditions_per_step: conditions per step; batch: K of the paper
            (samples per least-squares batch, twice: fit and loss).
        ridge: the per-condition least squares' ridge; alpha: the discriminator's weight;
        discriminator_every: h's update period (steps); lr: Adam's step.
        law: the composite law's settings (``controllers.neural_fly.policy.LAW``).
        tracking_gains, r0s: the selection's candidates for ``tracking_gain`` and
            ``r0_v2_s`` (every pair; either empty: keep ``law``'s).
        selection: the selection's cases.
    """

    seed: int = declare(0, quantity=SEED.with_(
        high=2**31 - 1, help="seeds torch and the batches; shifts the data draw"))
    data: CaseDistribution = DATA_CASES
    stride: int = declare(4, bounds=(1, 10**6), help="keep every STRIDE-th sample")
    skip_s: float = declare(0.5, unit="s", **POSITIVE, help="each case's first seconds dropped")
    hidden: int = declare(32, bounds=(1, 4096), help="tanh units per hidden layer")
    features: int = declare(8, bounds=(1, 256), help="the network's outputs (K - 3)")
    steps: int = declare(2000, bounds=(0, 10**7), help="DAIML steps")
    conditions_per_step: int = declare(4, bounds=(1, 10**4), help="conditions per DAIML step")
    batch: int = declare(32, bounds=(2, 10**6), help="samples per least-squares batch")
    ridge: float = declare(1e-3, **POSITIVE, help="the per-condition least squares' ridge")
    alpha: float = declare(0.01, **POSITIVE, help="the discriminator's weight")
    discriminator_every: int = declare(2, bounds=(1, 10**6),
                                       help="the discriminator's update period (steps)")
    lr: float = declare(3e-3, **POSITIVE, help="Adam's step")
    law: dict = field(default_factory=lambda: dict(DEFAULT_LAW))
    tracking_gains: tuple[float, ...] = TRACKING_GAINS
    r0s: tuple[float, ...] = PREDICTION_WEIGHTS_V2_S
    selection: CaseDistribution = SELECTION_CASES

    def __post_init__(self) -> None:
        check(self, "neural-fly training")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["data"], d["selection"] = self.data.to_dict(), self.selection.to_dict()
        d["tracking_gains"], d["r0s"] = list(self.tracking_gains), list(self.r0s)
        return d


# -- 1. data ---------------------------------------------------------------------------------
def training_cases(plant: PlantDescription, dist: CaseDistribution, config: SimConfig | None
                   = None):
    """The cases of ``dist`` on :data:`STRUCTURES`, every STRIBECK_EVERY-th with Stribeck
    friction (static friction drawn in :data:`STRIBECK_STATIC_NM`, seeded by ``dist``)."""
    cases = robust_cases(plant.arm, plant.motor, plant.sensor, config, dist, STRUCTURES)
    rng = np.random.default_rng(dist.seed + 1)
    arms, labels = list(cases.arms), [dict(x) for x in cases.labels]
    for j in range(0, cases.n, STRIBECK_EVERY):
        fs = float(rng.uniform(*STRIBECK_STATIC_NM))
        arms[j] = replace(arms[j], static_friction_nm=arms[j].coulomb_friction_nm + fs)
        labels[j]["static_friction_nm"] = arms[j].static_friction_nm
    return replace(cases, arms=arms, labels=labels)


def _probe(plant: PlantDescription, feedback: dict, law: dict, n: int, dt_s: float,
           vmax: float) -> NeuralFlyController:
    """The law with its learned part off (a zero network): what the data is measured with."""
    zero = Features([(np.zeros((N_INPUTS, 1)), np.zeros(1))])
    return NeuralFlyController(zero, np.zeros(zero.size), law, feedback, dt_s, vmax, n,
                               plant.arm, plant.motor, adapt=False)


def collect(plant: PlantDescription, cfg: NeuralFlyTrainConfig, log: Callable[[str], None] = print
            ) -> dict[str, np.ndarray]:
    """Stage 1: ``{"z", "y", "w", "known", "condition"}`` rows (inputs, residual in V, speed
    gate, the model's regressors, case index) of every training condition."""
    dist = replace(cfg.data, seed=cfg.data.seed + cfg.seed)
    cases = training_cases(plant, dist)
    ctrl = _probe(plant, plant.feedback(), cfg.law, cases.n, cases.config.control_dt_s,
                  cases.motors[0].supply_voltage_v)
    ctrl.record = []
    cases.run(cases.plant(islands=True), ctrl)
    rec = np.stack(ctrl.record)  # (T, N, 7): q_f, v_f, a_f, y_r, w_f, dV/dp, dV/dFc
    skip = int(round(cfg.skip_s / cases.config.control_dt_s))
    rec = rec[skip::cfg.stride]
    t, n = rec.shape[:2]
    rows = rec.transpose(1, 0, 2).reshape(t * n, rec.shape[2])
    z = inputs_of(rows[:, 0], rows[:, 1], rows[:, 2])
    log(f"stage 1/4: {n} training conditions ({', '.join(sorted({st.name for st in STRUCTURES}))}"
        f", Stribeck on every {STRIBECK_EVERY}rd), {t} samples each; residual RMS "
        f"{np.sqrt(np.mean(rows[:, 3] ** 2)):.3f} V")
    return {"z": z, "y": rows[:, 3], "w": rows[:, 4], "known": rows[:, 5:7],
            "condition": np.repeat(np.arange(n), t)}


# -- 2. DAIML --------------------------------------------------------------------------------
def _nets(cfg: NeuralFlyTrainConfig, n_conditions: int):
    import torch
    from torch import nn
    from torch.nn.utils.parametrizations import spectral_norm

    sizes = (N_INPUTS, cfg.hidden, cfg.hidden, cfg.features)
    phi = nn.Sequential(*[m for j in range(3) for m in (
        spectral_norm(nn.Linear(sizes[j], sizes[j + 1])),
        *((nn.Tanh(),) if j < 2 else ()))]).double()
    h = nn.Sequential(nn.Linear(cfg.features + N_KNOWN + 1, 32), nn.Tanh(),
                      nn.Linear(32, n_conditions)).double()
    del torch
    return phi, h


def _with_one(x, known):
    import torch

    return torch.cat([x, known, torch.ones(x.shape[0], 1, dtype=x.dtype)], dim=1)


def daiml(data: dict, cfg: NeuralFlyTrainConfig, log: Callable[[str], None] = print
          ) -> tuple[Features, list[dict]]:
    """Stage 2 (module docstring): the feature network, and the history (every 200 steps:
    the prediction loss and the discriminator's cross-entropy)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # deterministic, and the fastest for these tiny networks
    try:
        torch.manual_seed(cfg.seed)
        gen = np.random.default_rng(cfg.seed)
        z = torch.from_numpy(np.ascontiguousarray(data["z"], dtype=float))
        y = torch.from_numpy(np.ascontiguousarray(data["y"], dtype=float))
        w = torch.from_numpy(np.ascontiguousarray(data["w"], dtype=float))
        known = torch.from_numpy(np.ascontiguousarray(data["known"], dtype=float))
        cond = data["condition"]
        n_cond = int(cond.max()) + 1
        rows = [np.flatnonzero(cond == c) for c in range(n_cond)]
        phi, h = _nets(cfg, n_cond)
        opt_phi = torch.optim.Adam(phi.parameters(), lr=cfg.lr)
        opt_h = torch.optim.Adam(h.parameters(), lr=cfg.lr)
        ce = torch.nn.CrossEntropyLoss()
        eye = torch.eye(cfg.features + N_KNOWN + 1, dtype=torch.float64)
        history = []
        for step in range(cfg.steps):
            picked = gen.choice(n_cond, min(cfg.conditions_per_step, n_cond), replace=False)
            loss, feats, labels = 0.0, [], []
            for c in picked:
                idx = gen.choice(rows[c], 2 * cfg.batch, replace=False)
                fit, test = idx[:cfg.batch], idx[cfg.batch:]
                f_fit = _with_one(phi(z[fit]), known[fit])
                sw = w[fit].sqrt()[:, None]
                a_c = torch.linalg.solve((f_fit * sw).T @ (f_fit * sw) + cfg.ridge * eye,
                                         (f_fit * sw).T @ (y[fit] * sw[:, 0]))
                f_test = _with_one(phi(z[test]), known[test])
                loss = loss + torch.mean(w[test] * (f_test @ a_c - y[test]) ** 2)
                feats.append(f_test)
                labels.append(torch.full((cfg.batch,), int(c), dtype=torch.long))
            loss = loss / len(picked)
            f_all, c_all = torch.cat(feats), torch.cat(labels)
            adversary = ce(h(f_all), c_all)
            opt_phi.zero_grad()
            (loss - cfg.alpha * adversary).backward()
            opt_phi.step()
            if step % cfg.discriminator_every == 0:
                opt_h.zero_grad()
                ce(h(f_all.detach()), c_all).backward()
                opt_h.step()
            if step % 200 == 0 or step == cfg.steps - 1:
                history.append({"step": step, "prediction_mse_v2": float(loss.detach()),
                                "discriminator_ce": float(adversary.detach())})
                log(f"stage 2/4: DAIML step {step}: prediction MSE {float(loss.detach()):.2e} V^2, "
                    f"discriminator cross-entropy {float(adversary.detach()):.3f} (chance "
                    f"{np.log(n_cond):.3f})")
        phi.eval()
        with torch.no_grad():
            layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                      for m in phi if isinstance(m, torch.nn.Linear)]
    finally:
        torch.set_num_threads(threads)
    return Features(layers), history


# -- 3. prior --------------------------------------------------------------------------------
def fit_prior(features: Features, data: dict, ridge: float) -> tuple[np.ndarray, dict]:
    """Stage 3: a0, the weighted ridge least squares of y_r on phi over every condition, and
    the RMS before and after (V) overall and, mean over conditions, with each condition's own
    least-squares a_c (what adaptation could reach)."""
    phi = features(data["z"], data["known"])
    w, y = data["w"], data["y"]
    a = (phi * w[:, None]).T @ phi + ridge * w.sum() * np.eye(phi.shape[1])
    a0 = np.linalg.solve(a, (phi * w[:, None]).T @ y)

    def rms(r, sel=slice(None)):
        return float(np.sqrt(np.sum(w[sel] * r[sel] ** 2) / max(np.sum(w[sel]), 1e-300)))

    per = []
    for c in range(int(data["condition"].max()) + 1):
        sel = data["condition"] == c
        pc, wc = phi[sel], w[sel]
        ac = np.linalg.solve((pc * wc[:, None]).T @ pc + ridge * wc.sum() * np.eye(pc.shape[1]),
                             (pc * wc[:, None]).T @ y[sel])
        per.append(rms(y - phi @ ac, sel))
    return a0, {"samples": int(y.size), "rms_before_v": rms(y), "rms_prior_v": rms(y - phi @ a0),
                "rms_per_condition_v": float(np.mean(per)), "a0_norm": float(np.linalg.norm(a0))}


# -- 4. the law ------------------------------------------------------------------------------
def select_law(plant: PlantDescription, features: Features, a0: np.ndarray,
               cfg: NeuralFlyTrainConfig,
               log: Callable[[str], None] = print) -> tuple[dict, list[dict]]:
    """Stage 4: ``cfg.law`` with the pair (tracking gain, R0) of ``cfg.tracking_gains`` x
    ``cfg.r0s`` whose mean robust loss on the selection cases is lowest (ties: the first);
    and every candidate's."""
    if not cfg.tracking_gains or not cfg.r0s:
        return dict(cfg.law), []
    cases = training_cases(plant, replace(cfg.selection, seed=cfg.selection.seed + cfg.seed))
    y_model = model_outputs(cases, ReferenceModel())
    pl = cases.plant(islands=True)
    feedback = plant.feedback()
    scores = []
    for kg, r0 in ((kg, r0) for kg in cfg.tracking_gains for r0 in cfg.r0s):
        law = {**cfg.law, "tracking_gain": float(kg), "r0_v2_s": float(r0)}
        ctrl = NeuralFlyController(features, a0, law, feedback, cases.config.control_dt_s,
                                   cases.motors[0].supply_voltage_v, cases.n, plant.arm,
                                   plant.motor)
        ev = evaluate(ctrl, cases, pl, y_model=y_model, metrics=False)
        out = robust_loss(cases, ev.trajectory, y_model)
        scores.append({"tracking_gain": float(kg), "r0_v2_s": float(r0),
                       "loss": float(np.mean(out["loss"])),
                       "ringing": float(np.mean(out["RingingFraction"]))})
        log(f"stage 4/4: tracking gain {kg:g}, R0 {r0:g} V^2*s: robust loss "
            f"{scores[-1]['loss']:.4f}, ringing "
            f"{scores[-1]['ringing']:.3f}")
    best = min(range(len(scores)), key=lambda j: scores[j]["loss"])
    return {**cfg.law, "tracking_gain": scores[best]["tracking_gain"],
            "r0_v2_s": scores[best]["r0_v2_s"]}, scores


@dataclass
class Trained:
    features: Features
    a0: np.ndarray
    law: dict
    feedback: dict
    plant: PlantDescription
    reports: dict


def train(plant: PlantDescription | None = None, cfg: NeuralFlyTrainConfig | None = None,
          log: Callable[[str], None] = print) -> Trained:
    """The four stages (module docstring) for ``plant`` (default: the datasheet plant with
    ``ctff-adaptive-structural``'s feedback); ``log`` gets one line per step of progress."""
    plant, cfg = plant or PlantDescription(), cfg or NeuralFlyTrainConfig()
    timings = {}
    t0 = time.perf_counter()
    data = collect(plant, cfg, log)
    timings["data_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    features, history = daiml(data, cfg, log)
    timings["daiml_s"] = time.perf_counter() - t1
    a0, prior = fit_prior(features, data, cfg.ridge * 1e-3)
    log(f"stage 3/4: prior a0 on {prior['samples']} samples: residual RMS "
        f"{prior['rms_before_v'] * 1e3:.1f} mV -> {prior['rms_prior_v'] * 1e3:.1f} mV (a0), "
        f"{prior['rms_per_condition_v'] * 1e3:.1f} mV (each condition's own a_c)")
    t2 = time.perf_counter()
    law, selection = select_law(plant, features, a0, cfg, log)
    timings["selection_s"] = time.perf_counter() - t2
    reports = {"daiml_history": history, "prior": prior, "selection": selection,
               "timings_s": timings}
    return Trained(features, a0, law, plant.feedback(), plant, reports)
