"""The plants the board runs on, each defined in one place: its nominal parameters, control
period and sensor, the payloads and randomisation ranges its training sees, its seen and unseen
variants, where its artifacts (gains files, checkpoints) live and the commands that make them.

* ``re40``: the datasheet arm (``armsim.params`` defaults) with today's suite
  (``armsim.experiments.scoreboard``), gains (``controllers/gains/NAME.json``) and checkpoints;
  its entry points at those definitions, so its board is the board.
* ``xl330``: the Dynamixel XL330 twin fitted to real servo logs (``results/xl330/fitted.json``,
  a Stribeck and load-dependent gear friction, a 4096-count encoder, a 7.5 V PWM drive), run at
  the servo's bus period of 5 ms (the logs are 5.3 ms apart). Its unseen variants: BAM's
  Coulomb + viscous model of the same logs (``arm_models/xl330_bam_m1.json``, fitted to the same
  records and used by no tuning), the supply at 70 % and a bus delay of one and two
  periods.
* a config FILE (``fitted.json`` of ``armsim identify`` / ``fit-servo``, or any experiment
  config): the same rules as ``xl330`` around its parameters and control period; its
  artifacts in ``FILE_STEM-prepared/`` beside it.

The encoder offset a fit finds (``sensor.offset_rad``) is the rig's calibration, not the
plant's: every plant here reads the angle with a zero offset.

``armsim prepare --plant NAME`` runs every :class:`Step` of the plant whose artifact is
missing; a new family adds its step to :func:`twin_steps` (one line), which also puts it on
a twin's board.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from armsim.config import ExperimentConfig
from armsim.errors import UserError
from armsim.experiments.scoreboard import (
    DEFAULT_CONTROLLERS,
    PAYLOADS_KG,
    VARIANTS,
    HoldCase,
    Variant,
    friction,
)
from controllers import registry

ROOT = Path(__file__).resolve().parents[2]
XL330_FITTED = ROOT / "results" / "xl330" / "fitted.json"
XL330_BAM_M1 = ROOT / "arm_models" / "xl330_bam_m1.json"
XL330_CONTROL_DT_S = 0.005  # the servo's bus period (the BAM logs: about 5.3 ms apart)


@dataclass(frozen=True)
class Step:
    """One artifact of a plant and the command that makes it.

    Attributes:
        name: the board's name for it (``pid-tuned``, ``ann``, ...).
        controller: the registered controller it feeds.
        script: the ``scripts/NAME.py`` that makes it.
        argv: that script's arguments, without ``--plant`` and ``--out``.
        option: the controller option that reads it (None: a gains file).
        quick: arguments appended by ``armsim prepare --quick`` (a smoke test's budget).
    """

    name: str
    controller: str
    script: str
    argv: tuple[str, ...]
    option: str | None = None
    quick: tuple[str, ...] = ()


@dataclass(frozen=True)
class PlantSpec:
    """A plant of the board (module docstring).

    Attributes:
        name: its name (``re40``, ``xl330``) or the config file it was read from.
        description: one line.
        config: the nominal arm, motor, sensor and timing (control period).
        source: the config file (None: the datasheet defaults); the model-based laws' model.
        payloads_kg: the board's payloads.
        train_payloads_kg: the tuners' payloads (suite cases).
        payload_range_kg: the trainers' payload range (randomisation).
        variants: the board's variants (seen, then unseen).
        hold: the board's hold case.
        controllers: the board's controllers by default.
        steps: the artifacts the board needs and their commands.
        artifacts: the folder of its artifacts (None: the shipped paths of today).
    """

    name: str
    description: str
    config: ExperimentConfig
    source: Path | None
    payloads_kg: tuple[float, ...]
    train_payloads_kg: tuple[float, ...]
    payload_range_kg: tuple[float, float]
    variants: tuple[Variant, ...]
    hold: HoldCase
    controllers: tuple[str, ...]
    steps: tuple[Step, ...] = ()
    artifacts: Path | None = None

    def step(self, name: str) -> Step | None:
        return next((s for s in self.steps if s.name == name), None)

    def artifact(self, step: Step) -> Path:
        """Where ``step``'s artifact is written (and read)."""
        if self.artifacts is None:
            raise UserError(f"plant {self.name}: its artifacts are the shipped ones")
        sub = "gains" if step.option is None else "checkpoints"
        return self.artifacts / sub / f"{step.name}.json"

    def command(self, step: Step, quick: bool = False) -> str:
        """The printed command of ``step``."""
        return shlex.join(["python", f"scripts/{step.script}", *self.argv(step, quick)])

    def argv(self, step: Step, quick: bool = False) -> list[str]:
        return [*step.argv, *(step.quick if quick else ()), "--plant", self.plant_arg,
                "--out", _shown(self.artifact(step))]

    @property
    def plant_arg(self) -> str:
        return self.name if self.name in PLANTS else _shown(Path(self.name))

    def model_options(self, controller: str) -> dict:
        """The options a model-based law needs on this plant: its ``model`` file."""
        if self.source is None or "model" not in registry.options_of(controller):
            return {}
        return {"model": _shown(self.source)}

    def resolve(self, choice: str) -> tuple[str, dict]:
        """A board choice on this plant: (the choice for ``controllers.registry``, options to
        add). A shipped name or artifact-reading controller with no artifact here is an error
        naming the command that makes it.

        Raises:
            UserError: no artifact for this plant.
        """
        if self.artifacts is None:
            return choice, {}
        step = self.step(choice)
        if step is not None:
            path = self.artifact(step)
            if not path.is_file():
                raise UserError(f"{choice} has no artifact for plant {self.name} ({_shown(path)}"
                                f"); make it with `{self.command(step)}` or `armsim prepare "
                                f"--plant {self.plant_arg}`")
            if step.option is None:
                return _shown(path), {}
            return step.controller, {step.option: _shown(path)}
        if choice in registry.shipped_gains() or (
                choice in registry.names() and registry.default_artifact(choice) is not None):
            raise UserError(f"{choice} has no artifact for plant {self.name}: its shipped one "
                            f"is for re40; plant {self.name} has "
                            f"{', '.join(s.name for s in self.steps) or 'none'} (`armsim "
                            f"prepare --plant {self.plant_arg}`)")
        return choice, {}


def _shown(path: Path) -> str:
    """``path`` relative to the repository where inside it (as commands print it)."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


# -- the rules of a twin -------------------------------------------------------------------
TUNE = ("--seeds", "100", "101", "102", "--maxiter", "12", "--popsize", "5", "--quiet")
QUICK_TUNE = ("--seeds", "100", "--maxiter", "1", "--popsize", "2", "--duration", "5")
QUICK_NEURAL = ("--ident-cases", "4", "--generations", "1", "--popsize", "4",
                "--tuning-cases", "2", "--case-duration", "5")


def twin_steps() -> tuple[Step, ...]:
    """Every artifact the board of a twin needs, with small budgets (``armsim prepare``
    runs them; a new family adds one line)."""
    return (
        Step("pid-tuned", "pid", "tune_pid.py", ("--controller", "pid", *TUNE,
                                                 "--name", "pid-tuned"), quick=QUICK_TUNE),
        Step("pid2dof-tuned", "pid2dof", "tune_pid.py",
             ("--controller", "pid2dof", *TUNE, "--name", "pid2dof-tuned"), quick=QUICK_TUNE),
        Step("pid2dof-ff-tuned", "pid2dof", "tune_pid.py",
             ("--controller", "pid2dof", "--kff-vel-range", "0", "3", "--kff-acc-range", "0",
              "0.2", *TUNE, "--name", "pid2dof-ff-tuned"), quick=QUICK_TUNE),
        Step("ctff-tuned", "ctff", "tune_pid.py", ("--controller", "ctff", *TUNE,
                                                   "--name", "ctff-tuned"), quick=QUICK_TUNE),
        Step("ctff-adaptive-tuned", "ctff-adaptive", "tune_pid.py",
             ("--controller", "ctff-adaptive", "--gamma-i-range", "0", "100",
              "--gamma-e-range", "0", "20", "--gamma-f-range", "0", "20", *TUNE,
              "--name", "ctff-adaptive-tuned"), quick=QUICK_TUNE),
        Step("ann", "ann", "train_ann.py",
             ("--ident-cases", "48", "--epochs", "30", "--lbfgs", "20", "--generations", "6",
              "--popsize", "6", "--tuning-cases", "8", "--gate-seeds", "--gate-advisory",
              "--no-check", "--quiet"), "checkpoint",
             (*QUICK_NEURAL, "--epochs", "1", "--lbfgs", "0")),
        Step("ann-adaptive", "ann-adaptive", "train_ann_adaptive.py",
             ("--ident-cases", "32", "--generations", "4", "--popsize", "6",
              "--tuning-cases", "8", "--gate-seeds", "--gate-advisory", "--no-check", "--quiet"),
             "checkpoint", QUICK_NEURAL),
        Step("ann-mrc", "ann-mrc", "train_ann_mrc.py",
             ("--epochs", "300", "--quiet"),
             "checkpoint", ("--episodes", "2", "--plant-epochs", "1", "--plant-rollout-epochs",
                            "0", "--epochs", "1", "--sequences", "4", "--batch-size", "4")),
        Step("rl", "rl", "train_rl.py", ("--timesteps", "500000", "--no-eval", "--quiet"),
             "policy", ("--timesteps", "2048", "--n-steps", "64", "--batch-size", "64",
                        "--envs", "4")),
    )


TWIN_CONTROLLERS = ("pid", *(s.name for s in twin_steps()))  # the study's PID, then each artifact


def twin_variants(cfg: ExperimentConfig,
                  other_models: tuple[tuple[str, str, ExperimentConfig], ...] = ()
                  ) -> tuple[Variant, ...]:
    """The variants of a twin: seen (the nominal twin; 1e-3 rad of noise; friction x2 and
    resistance +30 %, the twin's parameter uncertainty, inside the trainers' randomisation)
    and unseen (each other model fitted to the same records, all its parameters; the supply
    at 70 %; the angle one and two control periods late, a bus delay).

    No joint compliance: MuJoCo's explicit spring step is checked at the bare link
    (``armsim.params.check_flexible_step``), and a servo's horn is too light for any spring
    that would matter under its load at a 1 ms physics step."""
    dt = cfg.sim.control_dt_s
    out = [Variant("nominal", "the nominal twin"),
           Variant("noise-1e-3", "sensor noise, 1e-3 rad std on every reading",
                   values=(("noise_std_rad", 1e-3),)),
           Variant("friction-x2", "the friction x2 (Coulomb and viscous)", scale=friction(2.0)),
           Variant("resistance+30%", "winding resistance +30 %",
                   scale=(("resistance_ohm", 1.3),)),
           Variant("friction-x2+resistance+30%", "friction x2 and resistance +30 %",
                   scale=(*friction(2.0), ("resistance_ohm", 1.3)))]
    for name, what, other in other_models:
        values = []
        for part in ("arm", "motor"):
            mine, theirs = getattr(cfg, part).to_dict(), getattr(other, part).to_dict()
            values += [(k, v) for k, v in theirs.items()
                       if k != "payload_kg" and mine.get(k) != v and v is not None]
        out.append(Variant(name, what, values=tuple(values), unseen=True))
    out.append(Variant("supply-70%", f"the supply at 70 % "
                       f"({0.7 * cfg.motor.supply_voltage_v:.3g} V; the controllers are told "
                       f"{cfg.motor.supply_voltage_v:g} V)",
                       scale=(("supply_voltage_v", 0.7),), unseen=True))
    for k in (1, 2):
        out.append(Variant(f"delay-{k * dt * 1e3:g}ms", f"the angle measured {k} control "
                           f"period{'s' if k > 1 else ''} ({k * dt * 1e3:g} ms) late",
                           values=(("delay_s", k * dt),), unseen=True))
    return tuple(out)


def twin(name: str, description: str, path: Path, control_dt_s: float | None = None,
         artifacts: Path | None = None,
         other_models: tuple[tuple[str, str, Path], ...] = ()) -> PlantSpec:
    """The plant of a config file (a fitted twin): its parameters and sensor (offset zeroed),
    ``control_dt_s`` (default: the file's), payloads from none to its own (5 steps), the
    trainers' payloads up to 1.25x its own."""
    cfg = ExperimentConfig.from_file(path)
    sim = {} if control_dt_s is None else {"control_dt_s": control_dt_s}
    cfg = cfg.with_(controller="pid", options={}, sensor={"offset_rad": 0.0}, sim=sim,
                    payload_events=(), faults=())
    p = cfg.arm.payload_kg
    if not p > 0:
        raise UserError(f"plant {path}: its arm's payload_kg is {p:g}; a twin's board ranges "
                        f"its payload from 0 to that of its record, so it must be > 0")
    payloads = tuple(round(p * k / 4, 6) for k in range(5))
    others = tuple((n, w, ExperimentConfig.from_file(f)) for n, w, f in other_models)
    hold_kg = round(0.8 * p, 6)
    return PlantSpec(name, description, cfg, Path(path), payloads,
                     (0.0, round(p / 2, 6), p), (0.0, round(1.25 * p, 6)),
                     twin_variants(cfg, others),
                     HoldCase(angle_rad=0.6, pick_up_kg=hold_kg), TWIN_CONTROLLERS,
                     twin_steps(), artifacts or Path(path).parent / f"{Path(path).stem}-prepared")


def re40() -> PlantSpec:
    """The datasheet plant: today's board, artifacts at today's paths (made by the commands
    each records, ``armsim controllers``)."""
    return PlantSpec("re40", "the datasheet arm: maxon RE 40, 0.3 m link (armsim.params)",
                     ExperimentConfig(), None, PAYLOADS_KG, (0.0, 0.5, 1.0), (0.0, 1.5),
                     VARIANTS, HoldCase(), DEFAULT_CONTROLLERS, (), None)


def xl330() -> PlantSpec:
    return twin("xl330", "the Dynamixel XL330 twin fitted to the BAM logs "
                "(results/xl330/fitted.json), 5 ms bus period, 4096-count encoder",
                XL330_FITTED, XL330_CONTROL_DT_S, ROOT / "controllers" / "plants" / "xl330",
                other_models=(("bam-m1", "BAM's Coulomb + viscous model of the same logs "
                               "(arm_models/xl330_bam_m1.json; no tuning saw it)",
                               XL330_BAM_M1),))


PLANTS: dict[str, Callable[[], PlantSpec]] = {"re40": re40, "xl330": xl330}


def plant(text: str | None) -> PlantSpec:
    """A plant by name (:data:`PLANTS`) or config file; None: re40.

    Raises:
        UserError: an unknown name, or a file that is not a config.
    """
    if text is None or text == "re40":
        return re40()
    if text in PLANTS:
        return PLANTS[text]()
    path = Path(text)
    if not path.suffix.lower() == ".json":
        raise UserError(f"--plant {text}: not a plant ({', '.join(PLANTS)}) nor a config "
                        f"file (FILE.json, e.g. a fitted.json)")
    if not path.is_file():
        raise UserError(f"--plant {text}: no such file")
    return twin(text, f"the twin of {path.name}", path)


def add_plant_arg(p) -> None:
    """``--plant NAME|FILE`` (default re40)."""
    p.add_argument("--plant", default=None, metavar="NAME|FILE",
                   help=f"the plant: {', '.join(PLANTS)} (default re40, the datasheet arm) "
                        f"or a config file such as a fitted.json; its parameters, control "
                        f"period, variants and artifacts (armsim/experiments/plants.py)")

