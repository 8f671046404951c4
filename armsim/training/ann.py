"""Training the neural-feedforward controller ``ann`` (``armsim train ann``), in four seeded
stages, bit for bit on the same software (docs/training.md):

1. identification data (:func:`collect_identification`): the batched plant over randomised
   plants driven by a 2-DOF PI with feedforward; (angle, speed, acceleration, payload,
   friction and resistance factors) -> applied voltage, while the arm moves;
2. the network V = f0(x) + p f1(x) (:func:`fit_network`, torch float64: Adam, then L-BFGS);
3. the law's scalars (:func:`tune_scalars`) by CMA-ES (the ``cmaes`` library, seeded, on the
   unit box of :data:`BOUNDS`) in the batched loop on ``TUNING_CASES``, scored by ``tracking_loss``;
4. selection (``armsim.training.population.select``): steps from rest and random steps on the
   selection seeds at 0-2 kg, rejected for a limit cycle or a wrong-way kick as the
   scoreboard's detectors see them (and, with a margin, for an Ms beyond it); the earlier
   generations' means are tried, newest first.

Options for a robust form (``AnnTrainConfig``): ``base``, an ``ann`` checkpoint whose network is
kept (stages 1 and 2 skipped); ``cases="robust"``, the scalars tuned on the tuning cases on
the training structures (``armsim.training.cases.robust_cases``) scored by ``robust_loss``
(the limit-cycle penalty); ``max_ms``, the tuners' margin constraint on the law's sensitivity
peak over the linearised training structures (``armsim.training.loop_laws``); ``bounds``, the
CMA-ES box (a margin asks for a lower kp than :data:`BOUNDS` allows).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from armsim.errors import TrainingError, UserError
from armsim.metrics import WRONG_WAY_MIN_RAD
from armsim.params import ArmParams, MotorParams, SimConfig
from armsim.quantity import SEED, Quantity, check, declare
from armsim.randomization import CaseDistribution, draw
from armsim.reference_model import ReferenceModel
from armsim.training.cases import (
    SELECTION_SEEDS,
    TUNING_CASES,
    robust_cases,
    robust_loss,
    tracking_loss,
)
from armsim.training.population import (
    GATE_HOLD_S,
    GATE_PAYLOADS_KG,
    PopulationObjective,
    Problem,
    select,
)
from controllers.ann.network import NET_ARRAYS, InverseDynamicsNet, features
from controllers.ann.policy import FIXED, TUNED, NeuralFeedforwardController
from controllers.pid2dof import PID2DOF

IDENT_CASES = CaseDistribution(n_cases=192, max_switches=2, hold_s=(0.3, 6.0),
                               level_rad=(-0.8, 0.8), noise_std_rad=(0.0, 0.0),
                               noise_free_fraction=1.0, seed=12345)
IDENT_DRIVER = {"kp": 200.0, "ki": 400.0, "kd": 0.0, "kff_vel": 1.4, "kff_acc": 0.015}
IDENT_CHUNK = 48  # arms per identification plant (memory: about 260 MB per run)
IDENT_THREADS = 2  # identification plants run at a time (each its own; bits: the same)
# CMA-ES search box of the tuned scalars: (low, high, log scale)
BOUNDS = {"kp": (20.0, 200.0, False), "ki": (0.0, 400.0, False),
          "gamma_i": (1.0, 1000.0, True), "gamma_e": (0.0, 100.0, False),
          "sigma0_rad": (1e-4, 1e-1, True), "ki_exponent": (0.0, 2.0, False)}
START = {"kp": 180.0, "ki": 350.0, "gamma_i": 10.0, "gamma_e": 50.0, "sigma0_rad": 1e-3,
         "ki_exponent": 1.2}
# Declared once for both neural trainings (``ann``, ``ann-adaptive``) and their flags
GENERATIONS = Quantity("CMA-ES generations", integer=True, low=0, high=10_000)
POPSIZE = Quantity("CMA-ES candidates per generation", integer=True, low=2, high=1000)
GATE_HOLD = Quantity("hold of each step of the selection gate", "s", 1.0, 3600.0)
GATE_SEEDS = SEED.with_(help="random-step references of the gate's second part, never the "
                             "scoreboard's test seeds (none: skip it)")
CASES = Quantity("randomised cases", integer=True, low=1, high=10_000)
CASE_DURATION = Quantity("length of each identification and tuning case", "s", 5.0, 3600.0)


@dataclass(frozen=True)
class AnnTrainConfig:
    """One training run (defaults: the shipped checkpoint's).

    Attributes:
        seed: shifts the identification draw, and seeds the network and the CMA-ES.
        ident: the identification cases (``seed`` added to its seed).
        stride: keep every ``stride``-th step of the identification runs.
        min_speed_rad_s: samples slower than this are dropped.
        hidden: tanh units per part of the network.
        train_samples, validation_samples: samples for fitting and for the validation RMS.
        epochs, batch_size, learning_rate: Adam (cosine schedule).
        lbfgs_iterations: L-BFGS iterations after Adam (0: none).
        tuning: the cases the scalars are tuned on (the same for the robust baseline).
        generations, popsize, step: the CMA-ES (step: its initial sigma in the unit box).
        fixed: the law's fixed scalars (``controllers.ann.policy.FIXED``).
        gate_hold_s: the hold of each step of the selection gate (s).
        gate_seeds: the random-step references of the gate's second part
            (``armsim.training.population.random_gate``; empty: none).
        base: an ``ann`` checkpoint whose network is kept (None: identify and fit one).
        cases: ``"randomized"`` (``tuning`` as drawn) or ``"robust"`` (``tuning`` on the
            training structures, scored by ``robust_loss``).
        max_ms: the margin constraint on the tuned law (None: none).
        bounds: the CMA-ES box, name -> (low, high, log scale).
    """

    seed: int = declare(0, quantity=SEED.with_(
        help="shifts the identification draw; seeds the network and the CMA-ES"))
    ident: CaseDistribution = IDENT_CASES
    stride: int = declare(5, bounds=(1, 10**6), help="keep every STRIDE-th step")
    min_speed_rad_s: float = declare(0.02, unit="rad/s", bounds=(0, math.inf), low_open=True,
                                     help="slower samples are dropped")
    hidden: int = declare(16, bounds=(1, 1000), help="tanh units per part of the network")
    train_samples: int = declare(200_000, bounds=(100, 10**8),
                                 help="samples the network is fitted on")
    validation_samples: int = declare(100_000, bounds=(1, 10**9),
                                      help="samples of the validation RMS")
    epochs: int = declare(100, bounds=(0, 100_000), help="Adam epochs")
    batch_size: int = declare(2048, bounds=(1, 10**9), help="Adam minibatch")
    learning_rate: float = declare(3e-3, bounds=(0, math.inf), low_open=True,
                                   help="Adam learning rate")
    lbfgs_iterations: int = declare(60, bounds=(0, 100_000), help="L-BFGS iterations after Adam")
    tuning: CaseDistribution = TUNING_CASES
    generations: int = declare(16, quantity=GENERATIONS)
    popsize: int = declare(10, quantity=POPSIZE)
    step: float = declare(0.25, bounds=(0, math.inf), low_open=True,
                          help="CMA-ES initial sigma in the unit box")
    fixed: dict = field(default_factory=lambda: dict(FIXED))
    gate_hold_s: float = declare(GATE_HOLD_S, quantity=GATE_HOLD)
    gate_seeds: tuple[int, ...] = declare(SELECTION_SEEDS, quantity=GATE_SEEDS)
    base: str | None = None
    cases: str = "randomized"
    max_ms: float | None = None
    bounds: dict = field(default_factory=lambda: dict(BOUNDS))

    def __post_init__(self) -> None:
        check(self, "neural training")
        if self.cases not in ("randomized", "robust"):
            raise UserError(f"neural training: cases must be randomized or robust, got "
                            f"{self.cases!r}")
        if self.max_ms is not None and not (isinstance(self.max_ms, int | float)
                                            and 1.0 < self.max_ms < math.inf):
            raise UserError(f"neural training: max_ms must be a number above 1, got "
                            f"{self.max_ms!r}")
        if set(self.bounds) != set(BOUNDS) or any(
                not (0 <= lo < hi < math.inf) or (log and lo <= 0)
                for lo, hi, log in self.bounds.values()):
            raise UserError(f"neural training: bounds must give {', '.join(BOUNDS)} as "
                            f"(low, high, log) with 0 <= low < high (low > 0 on a log scale)")
        if set(self.fixed) != set(FIXED):
            raise UserError(f"neural training: fixed must set {', '.join(FIXED)}")

    @property
    def ident_cases(self) -> CaseDistribution:
        return replace(self.ident, seed=self.ident.seed + self.seed)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ident"], d["tuning"] = self.ident.to_dict(), self.tuning.to_dict()
        return d


# -- 1. identification data -------------------------------------------------------------------
def collect_identification(cfg: AnnTrainConfig, arm: ArmParams | None = None,
                           motor: MotorParams | None = None,
                           log: Callable[[str], None] = print, sim: SimConfig | None = None
                           ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The identification samples: X (n, 6) = (angle, speed, acceleration, payload, friction
    factor, resistance factor), Y (n,) the applied voltage, and a summary. ``sim``: the
    physics step and control period (default 1 ms both)."""
    cases = draw(cfg.ident_cases, arm, motor, config=sim)
    dt = cases.config.physics_dt_s
    n_steps = cases.config.n_steps
    keep = np.arange(0, n_steps - 1, cfg.stride)
    chunks = [slice(start, min(cases.n, start + IDENT_CHUNK))
              for start in range(0, cases.n, IDENT_CHUNK)]

    def collect(sel: slice):
        part = cases.subset(sel)
        t0 = time.perf_counter()
        plant = part.plant(islands=True)
        ctrl = PID2DOF(cases.config.control_dt_s, plant.motors[0].supply_voltage_v,
                       n_arms=part.n, **IDENT_DRIVER)
        tr = part.run(plant, ctrl)
        th, w = tr.columns["angle_rad"], tr.columns["velocity_rad_s"]
        v, p = tr.columns["voltage_v"], tr.columns["payload_kg"]
        acc = (w[1:] - w[:-1]) / dt
        th, w, v, p, acc = th[keep], w[keep], v[keep], p[keep], acc[keep]
        fs = np.broadcast_to(part.column("friction_factor"), th.shape)
        rs = np.broadcast_to(part.column("resistance_factor"), th.shape)
        moving = np.abs(w) > cfg.min_speed_rad_s
        return (np.stack([th, w, acc, p, fs, rs], axis=-1)[moving], v[moving],
                time.perf_counter() - t0)

    # Each chunk is a plant of its own (the layout is IDENT_CHUNK's, never the threads'), and
    # its compiled rollout holds no GIL: two chunks at a time use two cores, the same bits.
    X, Y = [], []
    threads = min(IDENT_THREADS, len(chunks))
    with ThreadPoolExecutor(threads) as pool:
        for sel, (x, y, wall) in zip(chunks, pool.map(collect, chunks), strict=True):
            X.append(x)
            Y.append(y)
            log(f"identification: arms {sel.start + 1}-{sel.stop} of {cases.n}, "
                f"{len(y)} samples ({wall:.1f} s)")
    X, Y = np.concatenate(X), np.concatenate(Y)
    return X, Y, {"samples": len(X), "cases": cases.n, "voltage_range_v": [float(Y.min()),
                                                                          float(Y.max())]}


# -- 2. the network ---------------------------------------------------------------------------
def torch_forward(params, x, p):
    """The network in torch (training only): ``params`` in ``NET_ARRAYS`` order, ``x`` the
    normalised features (N, 7), ``p`` the payloads (N,); returns V / vscale."""
    import torch

    w0, b0, a0, l0, c0, w1, b1, a1, l1, c1 = params
    f0 = torch.tanh(x @ w0.T + b0) @ a0 + x @ l0 + c0
    f1 = torch.tanh(x @ w1.T + b1) @ a1 + x @ l1 + c1
    return f0 + p * f1


def fit_network(X: np.ndarray, Y: np.ndarray, cfg: AnnTrainConfig,
                log: Callable[[str], None] = print) -> tuple[dict, dict]:
    """Fit V = f0(x) + p f1(x) to the samples (Adam, then L-BFGS); returns the arrays of
    ``controllers.ann.network.ARRAYS`` and a report (RMS per epoch, V)."""
    import torch

    torch.manual_seed(cfg.seed)
    z = features(X[:, 0], X[:, 1], X[:, 2], X[:, 4], X[:, 5])
    mu, sd = z.mean(0), z.std(0) + 1e-12
    vscale = float(np.std(Y))
    xt = torch.as_tensor((z - mu) / sd)
    pt = torch.as_tensor(np.ascontiguousarray(X[:, 3]))
    yt = torch.as_tensor(Y / vscale)
    n_in, h = xt.shape[1], cfg.hidden
    g = torch.Generator().manual_seed(cfg.seed)
    params = []
    for _ in range(2):
        params += [torch.randn(h, n_in, generator=g, dtype=torch.float64) / math.sqrt(n_in),
                   torch.zeros(h, dtype=torch.float64),
                   torch.randn(h, generator=g, dtype=torch.float64) * 0.1,
                   torch.zeros(n_in, dtype=torch.float64), torch.zeros((), dtype=torch.float64)]
    for prm in params:
        prm.requires_grad_(True)
    history = []
    if cfg.epochs:
        opt = torch.optim.Adam(params, lr=cfg.learning_rate)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs)
        n = xt.shape[0]
        for ep in range(cfg.epochs):
            perm = torch.randperm(n, generator=g)
            total = 0.0
            for i in range(0, n, cfg.batch_size):
                idx = perm[i:i + cfg.batch_size]
                loss = torch.mean((torch_forward(params, xt[idx], pt[idx]) - yt[idx]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            sched.step()
            rms = math.sqrt(total / n) * vscale
            history.append({"phase": "adam", "epoch": ep + 1, "rms_v": rms})
            if ep % 10 == 0 or ep == cfg.epochs - 1:
                log(f"network: Adam epoch {ep + 1}/{cfg.epochs}, RMS {rms * 1e3:.2f} mV")
    if cfg.lbfgs_iterations:
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=cfg.lbfgs_iterations, history_size=50,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-14,
                                tolerance_change=1e-16)

        def closure():
            opt.zero_grad()
            loss = torch.mean((torch_forward(params, xt, pt) - yt) ** 2)
            loss.backward()
            return loss

        opt.step(closure)
        with torch.no_grad():
            rms = math.sqrt(torch.mean((torch_forward(params, xt, pt) - yt) ** 2).item()) * vscale
        history.append({"phase": "lbfgs", "iterations": cfg.lbfgs_iterations, "rms_v": rms})
        log(f"network: L-BFGS {cfg.lbfgs_iterations} iterations, RMS {rms * 1e3:.2f} mV")
    arrays = {"mu": mu, "sd": sd, "vscale": np.array(vscale)}
    for k, prm in zip(NET_ARRAYS, params, strict=True):
        arrays[k] = prm.detach().numpy().copy()
    return arrays, {"history": history}


# -- 3. the scalars ---------------------------------------------------------------------------
def to_box(u: np.ndarray, names=TUNED, bounds=BOUNDS) -> np.ndarray:
    """Unit-box candidates (P, K) -> values (P, K) in ``names`` order (clipped to the box;
    log-scaled where ``bounds`` says: name -> (low, high, log))."""
    u = np.clip(np.atleast_2d(u), 0.0, 1.0)
    out = np.empty_like(u)
    for j, k in enumerate(names):
        lo, hi, log = bounds[k]
        out[:, j] = (np.exp(math.log(lo) + u[:, j] * (math.log(hi) - math.log(lo))) if log
                     else lo + u[:, j] * (hi - lo))
    return out


def to_unit(values: dict, names=TUNED, bounds=BOUNDS) -> np.ndarray:
    """The inverse of :func:`to_box` for one dict of values."""
    out = []
    for k in names:
        lo, hi, log = bounds[k]
        v = values[k]
        out.append((math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo)) if log
                   else (v - lo) / (hi - lo))
    return np.array(out)


class TunedLaw:
    """ann's controller factory: in the search (``armsim.training.population.Problem``),
    ``factory(per_arm, n_arms)``, the law of ``net`` with the searched scalars per arm and
    ``fixed``; in the gate, ``factory(n_arms)``, the law with ``fixed`` alone."""

    def __init__(self, net: InverseDynamicsNet, fixed: dict, control_dt_s: float,
                 supply_voltage_v: float) -> None:
        self.net, self.fixed = net, dict(fixed)
        self.control_dt_s, self.supply_voltage_v = control_dt_s, supply_voltage_v

    def __call__(self, per_arm: dict | int, n_arms: int | None = None
                 ) -> NeuralFeedforwardController:
        if n_arms is None:  # the gate: factory(n_arms)
            per_arm, n_arms = {}, per_arm
        return NeuralFeedforwardController(self.net, {**per_arm, **self.fixed},
                                           self.control_dt_s, self.supply_voltage_v,
                                           n_arms=n_arms)


class CaseLoss:
    """The search's score of every arm: ``tracking_loss``, or ``robust_loss`` on the
    training structures (``robust``)."""

    def __init__(self, robust: bool = False) -> None:
        self.robust = robust

    def __call__(self, cases, ev, y_model) -> np.ndarray:
        loss = robust_loss if self.robust else tracking_loss
        return loss(cases, ev.trajectory, y_model)["loss"]


def tuning_problem(cases, factory, names, robust: bool = False) -> Problem:
    """The neural trainings' search problem: ``cases`` (randomised, each arm its own
    constraint island) scored by :class:`CaseLoss` against the reference model."""
    return Problem(cases, tuple(names), factory, CaseLoss(robust), metrics=False, islands=True,
                   reference_model=ReferenceModel())


def worst_ms(factory, law: str, names, margin_plants, values: np.ndarray) -> np.ndarray:
    """Each candidate's (rows of ``values``) largest sensitivity peak on the margin plants
    (``armsim.training.loop_laws``; inf: unstable on one), its one-arm law from ``factory``."""
    from armsim.training.loop_laws import sensitivity_peaks

    return np.array([max(sensitivity_peaks(
        factory(dict(zip(names, map(float, row), strict=True)), 1), law, margin_plants))
        for row in np.atleast_2d(values)])


def mean_loss(objective: PopulationObjective, margin: Callable | None = None
              ) -> Callable[[np.ndarray], np.ndarray]:
    """Each candidate's loss, the mean over the cases, plus ``margin(values)`` (the margin
    constraint's penalty) where given."""
    def cost(values: np.ndarray) -> np.ndarray:
        loss = objective(values).mean(axis=1)
        return loss if margin is None else loss + margin(values)
    return cost


def margin_screen(factory, law: str, names, dt_s: float, max_ms: float | None,
                  arm: ArmParams | None = None, motor: MotorParams | None = None):
    """(the search's penalty ``values -> cost``, the gate's ``values dict -> worst Ms``) of the
    margin constraint ``max_ms`` on the training structures; (None, None) without one."""
    if max_ms is None:
        return None, None
    from armsim.training.loop_laws import margin_penalty, margin_plants

    plants = margin_plants(dt_s, arm=arm, motor=motor)
    return (lambda values: margin_penalty(worst_ms(factory, law, names, plants, values),
                                          max_ms),
            lambda c: float(worst_ms(factory, law, names, plants,
                                     np.array([[c[k] for k in names]]))[0]))


def tune_scalars(net: InverseDynamicsNet, cfg: AnnTrainConfig, arm: ArmParams | None = None,
                 motor: MotorParams | None = None, log: Callable[[str], None] = print,
                 executor=None, shards: int = 1, sim: SimConfig | None = None
                 ) -> tuple[dict, list[dict]]:
    """CMA-ES over the scalars of ``TUNED`` (see the module docstring), each generation in
    ``shards`` plants run by ``executor`` (``armsim.training.population``), the plant's
    timing ``sim`` (None: 1 ms); returns the final mean and the history (each generation's
    mean, best and median loss)."""
    def inside(k, v):  # START, or the box's centre where a narrowed box leaves it out
        lo, hi, log = cfg.bounds[k]
        return v if lo <= v <= hi else math.sqrt(lo * hi) if log else (lo + hi) / 2

    robust = cfg.cases == "robust"
    cases = (robust_cases(arm, motor, config=sim, dist=cfg.tuning) if robust else
             draw(cfg.tuning, arm, motor, config=sim))
    factory = TunedLaw(net, cfg.fixed, cases.config.control_dt_s,
                       cases.motors[0].supply_voltage_v)
    objective = PopulationObjective(tuning_problem(cases, factory, TUNED, robust), shards,
                                    executor)
    penalty, _ = margin_screen(factory, "ann", TUNED, cases.config.control_dt_s, cfg.max_ms,
                               arm, motor)
    start = {k: inside(k, v) for k, v in START.items()}
    return cma_search(mean_loss(objective, penalty), TUNED, cfg.bounds, start, cfg, log)


def cma_search(objective: Callable[[np.ndarray], np.ndarray], names, bounds: dict,
               start: dict, cfg, log: Callable[[str], None] = print
               ) -> tuple[dict, list[dict]]:
    """Seeded CMA-ES (``cmaes``) on the unit box of ``bounds`` from ``start``: ``objective``
    takes the values (P, K) of a population and returns their losses; ``cfg`` gives
    ``step``, ``seed``, ``popsize`` and ``generations``. Returns the final mean and the
    history (each generation's mean, best and median loss). ann's and ann-adaptive's."""
    from cmaes import CMA

    es = CMA(mean=to_unit(start, names, bounds), sigma=cfg.step,
             bounds=np.array([[0.0, 1.0]] * len(names)), seed=1 + cfg.seed,
             population_size=cfg.popsize)
    history = []
    t0 = time.perf_counter()
    for g in range(cfg.generations):
        u = np.array([es.ask() for _ in range(cfg.popsize)])
        f = objective(to_box(u, names, bounds))
        es.tell(list(zip(u, f.tolist(), strict=True)))
        mean = dict(zip(names, to_box(es.mean, names, bounds)[0].tolist(), strict=True))
        history.append({"generation": g + 1, "best_loss": float(f.min()),
                        "median_loss": float(np.median(f)), "mean": mean})
        log(f"tuning: generation {g + 1}/{cfg.generations}, loss best {f.min():.3f} median "
            f"{np.median(f):.3f} ({time.perf_counter() - t0:.0f} s); mean "
            + ", ".join(f"{k}={v:.4g}" for k, v in mean.items()))
    final = dict(zip(names, to_box(es.mean, names, bounds)[0].tolist(), strict=True))
    return final, history


# -- 4. selection ----------------------------------------------------------------------------
# -- all of it ---------------------------------------------------------------------------------
def base_network(path: str) -> tuple[dict, dict, dict, float, int, range]:
    """The network arrays of an ``ann`` checkpoint and its identification and fit reports, as
    :func:`train` reports its own (``AnnTrainConfig.base``)."""
    from controllers.ann.checkpoint import read_checkpoint

    meta, net, _ = read_checkpoint(path)
    fit = dict(meta.get("network_fit", {}))
    return (dict(net.arrays), meta.get("identification", {}), fit,
            float(fit.get("validation_rms_v", math.nan)), int(fit.get("train_samples", 0)),
            range(int(fit.get("validation_samples", 0))))


@dataclass
class Trained:
    arrays: dict
    scalars: dict
    reports: dict


def train(cfg: AnnTrainConfig, arm: ArmParams | None = None, motor: MotorParams | None = None,
          log: Callable[[str], None] = print, sim: SimConfig | None = None,
          gate_payloads_kg=GATE_PAYLOADS_KG, gate_kick_rad: float = WRONG_WAY_MIN_RAD,
          gate_required: bool = True, executor=None, shards: int = 1) -> Trained:
    """The four stages (module docstring); ``log`` gets one line per step of progress; each
    CMA-ES generation in ``shards`` plants, run by ``executor`` (``armsim.executors``; None:
    here; ``armsim.training.population``). ``arm``, ``motor``, ``sim``: the plant and its
    timing (default: the datasheet's, 1 ms); ``gate_payloads_kg``, ``gate_kick_rad``: the
    gate's payloads and wrong-way-kick bar; ``gate_required`` False: with no candidate
    passing, the final mean is kept (its verdict in the reports).

    Raises:
        TrainingError: no candidate passed the gate (no checkpoint should be written).
    """
    import torch

    timings = {}
    t0 = time.perf_counter()
    if cfg.base is not None:
        arrays, ident, fit, val_rms, n_train, va = base_network(cfg.base)
        net = InverseDynamicsNet(arrays)
        log(f"stages 1-2/4: the network of {cfg.base} (its identification and fit kept)")
    else:
        log("stage 1/4: identification data from the batched plant")
        X, Y, ident = collect_identification(cfg, arm, motor, log, sim)
        timings["identification_s"] = time.perf_counter() - t0
        rng = np.random.default_rng(cfg.seed)
        idx = rng.permutation(len(X))
        n_train = min(cfg.train_samples, len(X) // 2)
        tr, va = idx[:n_train], idx[n_train:n_train + cfg.validation_samples]
        log(f"stage 2/4: the inverse-dynamics network on {n_train} of {len(X)} samples")
        t1 = time.perf_counter()
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # deterministic, and the fastest for these tiny networks
        try:
            arrays, fit = fit_network(X[tr], Y[tr], cfg, log)
        finally:
            torch.set_num_threads(threads)
        net = InverseDynamicsNet(arrays)
        f0, f1 = net.parts(features(X[va, 0], X[va, 1], X[va, 2], X[va, 4], X[va, 5]))
        val_rms = float(np.sqrt(np.mean((f0 + X[va, 3] * f1 - Y[va]) ** 2)))
        log(f"network: validation RMS {val_rms * 1e3:.2f} mV on {len(va)} held-out samples")
        timings["network_s"] = time.perf_counter() - t1
    log(f"stage 3/4: CMA-ES over {', '.join(TUNED)} in the batched plant, {cfg.cases} cases"
        + ("" if cfg.max_ms is None else f", Ms <= {cfg.max_ms:g}") + " "
        f"({cfg.generations} generations x {cfg.popsize} candidates x {cfg.tuning.n_cases} "
        f"cases)")
    t2 = time.perf_counter()
    final, history = tune_scalars(net, cfg, arm, motor, log, executor, shards, sim)
    timings["tuning_s"] = time.perf_counter() - t2
    log("stage 4/4: selection gate (the scoreboard's limit-cycle and wrong-way-kick detectors)")
    t3 = time.perf_counter()
    candidates = [("final mean", final)] + [(f"generation {h['generation']} mean", h["mean"])
                                            for h in reversed(history[:-1])]
    supply_v = (motor or MotorParams()).supply_voltage_v
    dt = 1e-3 if sim is None else sim.control_dt_s
    _, screen = margin_screen(TunedLaw(net, cfg.fixed, dt, supply_v), "ann", TUNED, dt,
                              cfg.max_ms, arm, motor)
    chosen, gates = select(candidates,
                           lambda c: TunedLaw(net, {**c, **cfg.fixed}, dt, supply_v),
                           arm, motor, hold_s=cfg.gate_hold_s, seeds=cfg.gate_seeds, log=log,
                           screen=screen, max_ms=cfg.max_ms, control_dt_s=dt,
                           payloads_kg=gate_payloads_kg, kick_bar_rad=gate_kick_rad)
    timings["gate_s"] = time.perf_counter() - t3
    if chosen is None and not gate_required:
        chosen = candidates[0][1]
        log("gate: no candidate passed; the final mean is kept (the gate is advisory here)")
    if chosen is None:
        raise TrainingError("no candidate passed the selection gate (limit cycle or "
                            "wrong-way kick); no checkpoint written")
    reports = {"identification": ident, "network_fit": {**fit, "validation_rms_v": val_rms,
                                                        "train_samples": n_train,
                                                        "validation_samples": len(va)},
               **({} if cfg.base is None else {"base": cfg.base}),
               "tuning_history": history, "gate": gates, "timings_s": timings}
    if shards != 1:  # the shipped checkpoints' layout, 1, is not written (their bytes stay)
        reports["plants_per_generation"] = shards
    return Trained(arrays, {**chosen, **cfg.fixed}, reports)
