"""Training the neural-feedforward controller ``ann`` (``armsim train ann``), in four seeded
stages, bit for bit on the same software (docs/training.md):

1. identification data (:func:`collect_identification`): the batched plant over randomised
   plants driven by a 2-DOF PI with feedforward; (angle, speed, acceleration, payload,
   friction and resistance factors) -> applied voltage, while the arm moves;
2. the network V = f0(x) + p f1(x) (:func:`fit_network`, torch float64: Adam, then L-BFGS);
3. the law's scalars (:func:`tune_scalars`) by CMA-ES (the ``cmaes`` library, seeded, on the
   unit box of :data:`BOUNDS`) in the batched loop on ``TUNING_CASES``, scored by ``tracking_loss``;
4. selection (:func:`gate`, :func:`random_gate`): steps from rest and random steps on the
   selection seeds at 0-2 kg, rejected for a limit cycle or a wrong-way kick as the
   scoreboard's detectors see them; the earlier generations' means are tried, newest first.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from armsim.errors import TrainingError, UserError
from armsim.evaluate import cases_of, evaluate, model_outputs
from armsim.metrics import WRONG_WAY_MIN_RAD
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.quantity import SEED, Quantity, check, declare
from armsim.randomization import CaseDistribution, draw, scaled_plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from armsim.training.cases import SELECTION_SEEDS, TUNING_CASES, tracking_loss
from controllers.ann.network import NET_ARRAYS, InverseDynamicsNet, features
from controllers.ann.policy import FIXED, TUNED, NeuralFeedforwardController
from controllers.pid2dof import PID2DOF

IDENT_CASES = CaseDistribution(n_cases=192, max_switches=2, hold_s=(0.3, 6.0),
                               level_rad=(-0.8, 0.8), noise_std_rad=(0.0, 0.0),
                               noise_free_fraction=1.0, seed=12345)
IDENT_DRIVER = {"kp": 200.0, "ki": 400.0, "kd": 0.0, "kff_vel": 1.4, "kff_acc": 0.015}
IDENT_CHUNK = 48  # arms per identification plant (memory: about 260 MB per run)
# CMA-ES search box of the tuned scalars: (low, high, log scale)
BOUNDS = {"kp": (20.0, 200.0, False), "ki": (0.0, 400.0, False),
          "gamma_i": (1.0, 1000.0, True), "gamma_e": (0.0, 100.0, False),
          "sigma0_rad": (1e-4, 1e-1, True), "ki_exponent": (0.0, 2.0, False)}
START = {"kp": 180.0, "ki": 350.0, "gamma_i": 10.0, "gamma_e": 50.0, "sigma0_rad": 1e-3,
         "ki_exponent": 1.2}
GATE_LEVELS_RAD = (0.0, -0.4, 0.55, -0.1, 0.35)  # steps from rest, 4 s holds
GATE_HOLD_S = 4.0
GATE_PAYLOADS_KG = (0.0, 0.5, 1.0, 1.5, 2.0)
GATE_FRICTION = (1.0, 2.0)
GATE_RESISTANCE = (1.0, 1.3)  # the random-step gate's resistance factors
GATE_DURATION_S = 20.0  # each random-step reference of the gate (the scoreboard's length)
DETECTORS = ("LimitCycle", "LimitCycleAmplitude", "WrongWayKick")  # what the gate reads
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
        gate_seeds: the random-step references of the gate's second part (:func:`random_gate`;
            empty: none).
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

    def __post_init__(self) -> None:
        check(self, "neural training")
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
                           log: Callable[[str], None] = print) -> tuple[np.ndarray, np.ndarray,
                                                                        dict]:
    """The identification samples: X (n, 6) = (angle, speed, acceleration, payload, friction
    factor, resistance factor), Y (n,) the applied voltage, and a summary."""
    cases = draw(cfg.ident_cases, arm, motor)
    dt = cases.config.physics_dt_s
    X, Y = [], []
    n_steps = cases.config.n_steps
    keep = np.arange(0, n_steps - 1, cfg.stride)
    for start in range(0, cases.n, IDENT_CHUNK):
        sel = slice(start, min(cases.n, start + IDENT_CHUNK))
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
        X.append(np.stack([th, w, acc, p, fs, rs], axis=-1)[moving])
        Y.append(v[moving])
        log(f"identification: arms {sel.start + 1}-{sel.stop} of {cases.n}, "
            f"{int(moving.sum())} samples ({time.perf_counter() - t0:.1f} s)")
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


class TuningObjective:
    """The loss of candidate scalars on the tuning cases, a whole population per batched
    plant run (the plant built once); ``last`` keeps the parts of the last call."""

    def __init__(self, net: InverseDynamicsNet, cfg: AnnTrainConfig, popsize: int,
                 arm: ArmParams | None = None, motor: MotorParams | None = None) -> None:
        self.net, self.cfg, self.popsize = net, cfg, popsize
        self.cases = draw(cfg.tuning, arm, motor)
        self.all = self.cases.tiled(popsize)
        self.plant = self.all.plant(islands=True)
        self.y_model = model_outputs(self.all, ReferenceModel())
        self.last: dict | None = None

    def __call__(self, scalars: np.ndarray) -> np.ndarray:
        n = self.cases.n
        per_arm = {k: np.repeat(scalars[:, j], n) for j, k in enumerate(TUNED)}
        ctrl = NeuralFeedforwardController(
            self.net, {**per_arm, **self.cfg.fixed}, self.all.config.control_dt_s,
            self.plant.motors[0].supply_voltage_v, n_arms=self.all.n)
        ev = evaluate(ctrl, self.all, self.plant, y_model=self.y_model, metrics=False)
        parts = tracking_loss(self.all, ev.trajectory, self.y_model)
        self.last = {k: v.reshape(self.popsize, n) for k, v in parts.items()}
        return self.last["loss"].mean(axis=1)


def tune_scalars(net: InverseDynamicsNet, cfg: AnnTrainConfig, arm: ArmParams | None = None,
                 motor: MotorParams | None = None, log: Callable[[str], None] = print
                 ) -> tuple[dict, list[dict]]:
    """CMA-ES over the scalars of ``TUNED`` (see the module docstring); returns the final
    mean and the history (each generation's mean, best and median loss)."""
    return cma_search(TuningObjective(net, cfg, cfg.popsize, arm, motor), TUNED, BOUNDS, START,
                      cfg, log)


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
def gate_cases(arm: ArmParams | None = None, motor: MotorParams | None = None,
               control_dt_s: float = 1e-3, hold_s: float = GATE_HOLD_S):
    """The gate's steps from rest at every payload of ``GATE_PAYLOADS_KG`` on every friction
    factor of ``GATE_FRICTION``, no sensor noise (``armsim.evaluate.Cases``)."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    grid = [(f, p) for f in GATE_FRICTION for p in GATE_PAYLOADS_KG]
    config = SimConfig(duration_s=hold_s * len(GATE_LEVELS_RAD), control_dt_s=control_dt_s)
    t = np.arange(config.n_steps) * config.physics_dt_s
    r = np.asarray(GATE_LEVELS_RAD)[np.minimum((t // hold_s).astype(int),
                                               len(GATE_LEVELS_RAD) - 1)]
    return cases_of([(*scaled_plant(replace(arm, payload_kg=p), motor, f), SensorParams())
                     for f, p in grid], np.repeat(r[:, None], len(grid), axis=1), config,
                    [{"friction_factor": f, "payload_kg": p} for f, p in grid])


def _detectors(cases, net, scalars: dict, controller=None) -> list[dict]:
    """Per case its label and the scoreboard's detectors (LimitCycle, LimitCycleAmplitude,
    WrongWayKick) for ``controller`` (default: the law of ``net`` and ``scalars``)."""
    ctrl = controller or NeuralFeedforwardController(
        net, scalars, cases.config.control_dt_s, cases.motors[0].supply_voltage_v,
        n_arms=cases.n)
    rows = evaluate(ctrl, cases).rows
    return [{**lab, **{name: r[name] for name in DETECTORS}}
            for lab, r in zip(cases.labels, rows, strict=True)]


def gate(net: InverseDynamicsNet, scalars: dict, fixed: dict = FIXED,
         arm: ArmParams | None = None, motor: MotorParams | None = None,
         controller=None, hold_s: float = GATE_HOLD_S) -> dict:
    """The selection gate (see the module docstring): ``{"pass", "limit_cycles",
    "worst_kick_rad", "cases"}``. ``controller``: any controller for the gate's arms instead
    of the one of ``net`` and ``scalars`` (for the test that it rejects a bad one)."""
    rows = _detectors(gate_cases(arm, motor, hold_s=hold_s), net, {**scalars, **fixed},
                      controller)
    cycles = sum(1 for r in rows if r["LimitCycle"] == 1.0)
    worst = max(r["WrongWayKick"] for r in rows)
    return {"pass": bool(cycles == 0 and worst <= WRONG_WAY_MIN_RAD), "limit_cycles": cycles,
            "worst_kick_rad": float(worst), "cases": rows}


def random_gate(net: InverseDynamicsNet, scalars: dict, fixed: dict = FIXED,
                arm: ArmParams | None = None, motor: MotorParams | None = None,
                seeds=SELECTION_SEEDS, controller=None) -> dict:
    """The gate's second part: the scoreboard's kind of random-step references (seeds
    ``seeds``, ``armsim.training.cases.SELECTION_SEEDS`` by default: neither the scoreboard's
    training nor its test seeds), 20 s each, at every payload of ``GATE_PAYLOADS_KG`` on
    friction x ``GATE_FRICTION`` and resistance x ``GATE_RESISTANCE``, no sensor noise, in one
    batched plant; rejected for any limit cycle as the scoreboard's detector sees it (a rare
    one, in one hold of one reference, that the steps from rest miss). ``{"pass",
    "limit_cycles", "cases"}``."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    grid = [(f, rf, p, seed) for f in GATE_FRICTION for rf in GATE_RESISTANCE
            for p in GATE_PAYLOADS_KG for seed in seeds]
    cases = cases_of([(*scaled_plant(replace(arm, payload_kg=p), motor, f, rf), SensorParams())
                      for f, rf, p, _ in grid],
                     [RandomStepsReference(seed=seed) for *_, seed in grid],
                     SimConfig(duration_s=GATE_DURATION_S),
                     [{"friction_factor": f, "resistance_factor": rf, "payload_kg": p,
                       "seed": seed} for f, rf, p, seed in grid])
    rows = _detectors(cases, net, {**scalars, **fixed}, controller)
    cycles = sum(1 for r in rows if r["LimitCycle"] == 1.0)
    return {"pass": cycles == 0, "limit_cycles": cycles, "cases": rows}


# -- all of it ---------------------------------------------------------------------------------
@dataclass
class Trained:
    arrays: dict
    scalars: dict
    reports: dict


def train(cfg: AnnTrainConfig, arm: ArmParams | None = None, motor: MotorParams | None = None,
          log: Callable[[str], None] = print) -> Trained:
    """The four stages (module docstring); ``log`` gets one line per step of progress.

    Raises:
        TrainingError: no candidate passed the gate (no checkpoint should be written).
    """
    import torch

    timings = {}
    t0 = time.perf_counter()
    log("stage 1/4: identification data from the batched plant")
    X, Y, ident = collect_identification(cfg, arm, motor, log)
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
    log(f"stage 3/4: CMA-ES over {', '.join(TUNED)} in the batched plant "
        f"({cfg.generations} generations x {cfg.popsize} candidates x {cfg.tuning.n_cases} "
        f"cases)")
    t2 = time.perf_counter()
    final, history = tune_scalars(net, cfg, arm, motor, log)
    timings["tuning_s"] = time.perf_counter() - t2
    log("stage 4/4: selection gate (the scoreboard's limit-cycle and wrong-way-kick detectors)")
    t3 = time.perf_counter()
    candidates = [("final mean", final)] + [(f"generation {h['generation']} mean", h["mean"])
                                            for h in reversed(history[:-1])]
    chosen, gates = None, []
    for name, c in candidates:
        g = gate(net, c, cfg.fixed, arm, motor, hold_s=cfg.gate_hold_s)
        entry = {"candidate": name, **{k: g[k] for k in ("pass", "limit_cycles",
                                                         "worst_kick_rad")}}
        text = (f"steps from rest: {g['limit_cycles']} limit cycles, worst kick "
                f"{g['worst_kick_rad'] * 1e3:.3f} mrad")
        if g["pass"] and cfg.gate_seeds:
            rg = random_gate(net, c, cfg.fixed, arm, motor, cfg.gate_seeds)
            entry.update({"pass": rg["pass"], "random_step_limit_cycles": rg["limit_cycles"],
                          "random_step_cases": len(rg["cases"])})
            text += (f"; random steps: {rg['limit_cycles']} limit cycles in "
                     f"{len(rg['cases'])} cases")
        gates.append(entry)
        log(f"gate: {name}: {text} -> {'pass' if entry['pass'] else 'reject'}")
        if entry["pass"]:
            chosen = c
            break
    timings["gate_s"] = time.perf_counter() - t3
    if chosen is None:
        raise TrainingError("no candidate passed the selection gate (limit cycle or "
                            "wrong-way kick); no checkpoint written")
    reports = {"identification": ident, "network_fit": {**fit, "validation_rms_v": val_rms,
                                                        "train_samples": n_train,
                                                        "validation_samples": len(va)},
               "tuning_history": history, "gate": gates, "timings_s": timings}
    return Trained(arrays, {**chosen, **cfg.fixed}, reports)
