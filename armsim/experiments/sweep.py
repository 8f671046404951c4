"""The network-size sweep (the study's Table 2): hidden sizes x seeds at a number of epochs.

Plan: for each seed, one identification data set and one NARX plant model (stage 1), reused
by every hidden size of that seed; then each (hidden size, seed) point trains its controller
through that frozen plant model (stage 2). So seeds vary the data, the plant model and the
controller's initial weights; within a seed only the network size changes.

Stage 2 trains its points together: the unfinished points, sorted by size, are cut into one
group per worker (:func:`plan_groups`), and each group trains as one batched computation
(the trainer's ``train_controllers``: the networks stacked, each with its own plant model,
data, clipping and Adam state), which gives each point the numbers of its training alone up
to rounding (``tests/test_batched.py``). A group then evaluates and writes its points one by
one.

Each point reports the MSE in the plant model (the controller's best validation loss: plant
model output against reference-model output, rad^2, the quantity the study's Table 2 lists)
and in the MuJoCo closed loop (ReferenceModelMSE on random-step references it was not trained
on, rad^2). Points write their files themselves; ``result.json`` is written last and marks
a point finished, so a rerun skips it and an interrupted run loses nothing finished.
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from armsim import plots
from armsim.errors import UserError, cut
from armsim.io import atomic_write_json, provenance
from armsim.results import stage as hold
from armsim.training.ann_mrc import train as trainer

STUDY_TABLE2 = {5: 4.34, 10: 0.21, 15: 0.0015}  # hidden neurons -> MSE at 500 epochs


@dataclass(frozen=True)
class SweepConfig:
    """What the sweep trains and how it is evaluated (defaults: the study's Table 2)."""

    hidden_sizes: tuple[int, ...] = (1, 2, 3, 5, 10, 15, 20)  # the study's: 5, 10, 15
    epochs: int = 500
    seeds: tuple[int, ...] = (0, 1, 2)
    activation: str = "sigmoid"
    n_sequences: int = 256  # controller training sequences (AnnMrcTrainConfig)
    n_episodes: int = 40  # identification episodes (ExcitationConfig)
    plant_epochs: int = 40
    plant_rollout_epochs: int = 20
    eval_payload_kg: float = 0.5
    eval_reference_seeds: tuple[int, ...] = (12345, 23456, 34567)
    eval_duration_s: float = 20.0
    extra: dict = field(default_factory=dict)  # recorded, not used

    def __post_init__(self) -> None:
        if not self.hidden_sizes or any(not (isinstance(h, int) and 1 <= h <= 1000)
                                        for h in self.hidden_sizes):
            raise UserError(f"hidden sizes must be integers in [1, 1000], got "
                            f"{self.hidden_sizes}")
        if not self.seeds or any(not (isinstance(s, int) and s >= 0) for s in self.seeds):
            raise UserError(f"seeds must be integers >= 0, got {self.seeds}")
        if not (isinstance(self.epochs, int) and 1 <= self.epochs <= 100000):
            raise UserError(f"epochs must be an integer in [1, 100000], got {self.epochs}")

    def to_dict(self) -> dict:
        return asdict(self)

    def train_config(self, hidden: int, seed: int):
        return trainer.AnnMrcTrainConfig(hidden=hidden, activation=self.activation,
                                   epochs=self.epochs, seed=seed, n_sequences=self.n_sequences,
                                   batch_size=min(256, self.n_sequences),
                                   excitation=trainer.ExcitationConfig(
                                       n_episodes=self.n_episodes, seed=seed),
                                   plant=trainer.PlantConfig(
                                       epochs=self.plant_epochs,
                                       rollout_epochs=self.plant_rollout_epochs))


def plant_dir(out: Path, seed: int) -> Path:
    return out / "plants" / f"seed{seed}"


def point_dir(out: Path, hidden: int, seed: int) -> Path:
    return out / "points" / f"h{hidden}-s{seed}"


# -- the two kinds of point (top-level functions: they run in worker processes) ---------
def plant_point(spec: dict) -> dict:
    """Identify the plant of one seed; writes plants/seed{s}/plant.npz and plant.json."""
    import torch

    from armsim.io import atomic_write_bytes

    cfg = SweepConfig(**_tuples(spec["sweep"]))
    out, seed = Path(spec["out"]), int(spec["seed"])
    d = plant_dir(out, seed)
    d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tcfg = cfg.train_config(cfg.hidden_sizes[0], seed)
    plant, report, ds = trainer.identify_plant(tcfg, None,
                                                                    log=lambda *_: None)
    import io

    buf = io.BytesIO()
    np.savez(buf, **{k: v.numpy() for k, v in plant.state_dict().items()})
    atomic_write_bytes(d / "plant.npz", buf.getvalue())
    record = {"seed": seed, "plant": tcfg.plant.to_dict(), "report": report, "dataset": ds,
              "seconds": time.perf_counter() - t0, "torch_threads": torch.get_num_threads()}
    atomic_write_json(d / "plant.json", record)  # written last: marks the plant finished
    return {"seed": seed, "validation": report["validation"], "seconds": record["seconds"]}


def load_plant(out: Path, seed: int):
    d = plant_dir(out, seed)
    meta = json.loads((d / "plant.json").read_text())
    with np.load(d / "plant.npz") as z:
        plant = trainer.frozen_plant(meta["plant"],
                                                          {k: z[k] for k in z.files})
    return plant, meta


def controller_group(spec: dict) -> list[dict]:
    """Train the (hidden, seed) points of ``spec["points"]`` as one batched computation, each
    through its seed's plant model; then evaluate and write each point (``result.json``
    last)."""
    cfg = SweepConfig(**_tuples(spec["sweep"]))
    out = Path(spec["out"])
    points = [(int(h), int(s)) for h, s in spec["points"]]
    t0 = time.perf_counter()
    plants = {s: load_plant(out, s) for s in sorted({s for _, s in points})}
    tcfgs = [cfg.train_config(h, s) for h, s in points]
    trained = trainer.train_controllers([plants[s][0] for _, s in points], tcfgs)
    t_train = time.perf_counter() - t0
    records = []
    for (hidden, seed), tcfg, (ctrl, report) in zip(points, tcfgs, trained, strict=True):
        plant, pmeta = plants[seed]
        d = point_dir(out, hidden, seed)
        d.mkdir(parents=True, exist_ok=True)
        ckpt = trainer.save_trained(d / "controller.json", tcfg, ctrl, plant, pmeta["report"],
                                    report, pmeta["dataset"], provenance=provenance())
        from controllers.ann_mrc import from_checkpoint

        mujoco = mujoco_mse(from_checkpoint(1e-3, tcfg.motor.supply_voltage_v, str(ckpt)), cfg)
        record = {"hidden": hidden, "seed": seed, "epochs": cfg.epochs,
                  "plant_model_mse": report["best_val_loss"], "best_epoch": report["best_epoch"],
                  "mujoco_reference_model_mse": mujoco["mean"], "mujoco_per_reference": mujoco,
                  "train_seconds": t_train, "trained_with": [list(p) for p in points],
                  "checkpoint": str(ckpt.relative_to(out))}
        atomic_write_json(d / "losses.json", report["history"])
        atomic_write_json(d / "result.json", record)  # written last: marks the point finished
        records.append(record)
    return records


def plan_groups(points: list[tuple[int, int]], n_groups: int) -> list[list[tuple[int, int]]]:
    """Cut the (hidden, seed) points into at most ``n_groups`` groups of similar cost.

    Points are sorted by size, so a group pads its networks to sizes close to its own; a
    group's cost per epoch is about its number of points times (the plant model's 24 hidden
    units + 10 inputs + its largest network), and the cut minimises the largest group's cost.
    """
    pts = sorted(points)
    if not pts:
        return []
    n_groups = max(1, min(n_groups, len(pts)))

    def cost(group) -> float:
        return len(group) * (34 + max(h for h, _ in group))

    # best[g][i]: the least largest cost of cutting pts[:i] into g groups, and the cuts
    best = {(0, 0): (0.0, [])}
    for g in range(1, n_groups + 1):
        for i in range(g, len(pts) + 1):
            options = [(max(best[(g - 1, j)][0], cost(pts[j:i])), best[(g - 1, j)][1] + [j])
                       for j in range(g - 1, i) if (g - 1, j) in best]
            best[(g, i)] = min(options, key=lambda o: o[0])
    starts = best[(n_groups, len(pts))][1]
    return [pts[a:b] for a, b in zip(starts, starts[1:] + [len(pts)], strict=True)]


def mujoco_mse(controller, cfg: SweepConfig) -> dict:
    """ReferenceModelMSE (rad^2) of a controller in the MuJoCo loop, on each evaluation
    reference (one run each), and their mean."""
    from armsim.evaluate import cases_of, evaluate
    from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
    from armsim.references import RandomStepsReference

    config = SimConfig(duration_s=cfg.eval_duration_s)
    arm = (ArmParams(payload_kg=cfg.eval_payload_kg), MotorParams(), SensorParams())
    vals = {str(s): evaluate(controller, cases_of([arm], [RandomStepsReference(seed=s)],
                                                  config)).rows[0]["ReferenceModelMSE"]
            for s in cfg.eval_reference_seeds}
    return {**vals, "mean": float(np.mean(list(vals.values())))}


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


# -- the driver ---------------------------------------------------------------------------
def check_or_write_config(out: Path, cfg: SweepConfig) -> bool:
    """True when ``out`` already holds this sweep (resume); raises if it holds another, or a
    sweep_config.json that is damaged."""
    from armsim.io import read_json

    path = out / "sweep_config.json"
    want = json.loads(json.dumps(cfg.to_dict()))
    if path.exists():
        have = read_json(path, what="sweep configuration")
        if not isinstance(have, dict):
            raise UserError(f"{path}: not a sweep configuration (a JSON object); use "
                            f"--overwrite to start the sweep afresh, or another --out")
        if have != want:
            diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
            raise UserError(f"{out} holds a sweep with other settings "
                            f"({', '.join(cut(k, 40) for k in diff[:10])}); use another --out, "
                            f"or --overwrite to start it afresh")
        return True
    atomic_write_json(path, want)
    return False


def finished(path: Path, keys: tuple[str, ...] = ()) -> dict | None:
    """The record a finished point (or plant) wrote at ``path``, or None when there is none
    or it is damaged (then the point runs again and replaces it)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(rec, dict) or any(k not in rec for k in keys):
        return None
    return rec


RESULT_KEYS = ("hidden", "seed", "epochs", "plant_model_mse", "mujoco_reference_model_mse",
               "best_epoch", "train_seconds")
PLANT_KEYS = ("seed", "plant", "report", "dataset")


def run_sweep(cfg: SweepConfig, out: Path, executor, progress: bool = True, log=print) -> dict:
    """Run (or resume) the sweep into ``out``; returns the summary also written there.
    Finished points are skipped; a point or plant whose record is damaged runs again."""
    out.mkdir(parents=True, exist_ok=True)
    resumed = check_or_write_config(out, cfg)
    sweep = json.loads(json.dumps(cfg.to_dict()))
    t0 = time.perf_counter()
    todo_plants = [{"sweep": sweep, "out": str(out), "seed": s} for s in cfg.seeds
                   if finished(plant_dir(out, s) / "plant.json", PLANT_KEYS) is None]
    points = [(h, s) for s in cfg.seeds for h in cfg.hidden_sizes]
    done = {(h, s) for h, s in points
            if finished(point_dir(out, h, s) / "result.json", RESULT_KEYS) is not None}
    jobs = int(getattr(executor, "jobs", 1))
    groups = plan_groups([p for p in points if p not in done], jobs)
    todo = [{"sweep": sweep, "out": str(out), "points": [list(p) for p in g]} for g in groups]
    log(f"sweep: {len(points)} points ({len(done)} already finished"
        f"{', resuming' if resumed else ''}), {len(todo_plants)} plant model(s) to identify, "
        f"{len(todo)} batched training group(s), executor {executor.name} with {jobs} job(s)")
    failures = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo_plants) + len(points) - len(done), desc="sweep",
                   unit="point")
    for stage, fn, specs in (("plant", plant_point, todo_plants),
                             ("controller", controller_group, todo)):
        # closing(): an exception here (Ctrl-C, SIGTERM) stops the executor's workers now
        with contextlib.closing(executor.run(fn, specs)) as records:
            for spec, rec in records:
                if bar is not None:
                    bar.update(len(spec.get("points", [None])))
                if isinstance(rec, Exception):
                    failures.append(str(rec))
                    log(f"{stage} point failed (after a retry): {rec}")
                elif stage == "plant":
                    hold("plant identified")
                elif stage == "controller":
                    write_summary(cfg, out)  # partial tables as groups finish
                    hold("points running")
                    if bar is not None:
                        bar.set_postfix(points=len(rec),
                                        mse=f"{min(r['plant_model_mse'] for r in rec):.3g}")
    if bar is not None:
        bar.close()
    summary = write_summary(cfg, out)
    summary["wall_seconds_this_run"] = time.perf_counter() - t0
    summary["failures"] = failures
    return summary


def collect(cfg: SweepConfig, out: Path) -> list[dict]:
    recs = []
    for s in cfg.seeds:
        for h in cfg.hidden_sizes:
            rec = finished(point_dir(out, h, s) / "result.json", RESULT_KEYS)
            if rec is not None:
                recs.append(rec)
    return recs


def table_rows(cfg: SweepConfig, recs: list[dict]) -> list[dict]:
    """Rows in the form of the study's Table 2, ours beside the study's."""
    rows = []
    for h in cfg.hidden_sizes:
        sel = [r for r in recs if r["hidden"] == h]
        pm = np.array([r["plant_model_mse"] for r in sel])
        mj = np.array([r["mujoco_reference_model_mse"] for r in sel])

        def pm_sd(a):
            if a.size == 0:
                return "n/a"
            return f"{a.mean():.3g} +- {a.std(ddof=1) if a.size > 1 else 0.0:.2g}"

        study = STUDY_TABLE2.get(h) if cfg.epochs == 500 else None
        rows.append({"network size": h, "epochs": cfg.epochs, "seeds": len(sel),
                     "MSE in plant model (rad^2)": pm_sd(pm),
                     "MSE in MuJoCo loop (rad^2)": pm_sd(mj),
                     "study MSE": "n/a" if study is None else f"{study:g}",
                     "study's size": "yes" if h in STUDY_TABLE2 else ""})
    return rows


def write_summary(cfg: SweepConfig, out: Path) -> dict:
    from armsim.results import markdown_table, write_table

    recs = collect(cfg, out)
    if not recs:
        return {"points": []}
    rows = table_rows(cfg, recs)
    write_table(rows, out / "table2", title="network size against MSE (the study's Table 2)")
    flat = [{k: r[k] for k in ("hidden", "seed", "epochs", "plant_model_mse",
                               "mujoco_reference_model_mse", "best_epoch", "train_seconds")}
            for r in recs]
    write_table(flat, out / "points")
    plot_sweep(cfg, recs, out / "table2.png")
    return {"points": flat, "table": rows, "markdown": markdown_table(rows),
            "trend_holds": trend_holds(cfg, recs)}


def trend_holds(cfg: SweepConfig, recs: list[dict]) -> dict:
    """Does a larger network give a lower mean MSE (the study's trend), in each setting, and
    is each decrease larger than the spread over seeds (the larger of the two standard
    deviations)? Judged over the study's sizes (5, 10, 15) where the sweep has two or more
    of them, else over all. ``*_floor_begins_at``: the smallest size whose mean is within
    the spread of the best mean (where more neurons stop helping)."""
    out = {}
    study = [h for h in cfg.hidden_sizes if h in STUDY_TABLE2]
    judged = study if len(study) > 1 else list(cfg.hidden_sizes)
    out["judged_sizes"] = judged
    for key in ("plant_model_mse", "mujoco_reference_model_mse"):
        stats = {}
        for h in cfg.hidden_sizes:
            g = np.array([r[key] for r in recs if r["hidden"] == h])
            if g.size:
                stats[h] = (float(g.mean()), float(g.std(ddof=1)) if g.size > 1 else 0.0)
        means = [stats[h][0] for h in judged if h in stats]
        stds = [stats[h][1] for h in judged if h in stats]
        out[key] = bool(len(means) > 1 and all(b < a for a, b in zip(means, means[1:],
                                                                       strict=False)))
        out[key + "_beyond_spread"] = bool(len(means) > 1 and all(
            a - b > max(sa, sb) for a, b, sa, sb in zip(means, means[1:], stds, stds[1:],
                                                         strict=False)))
        out[key + "_ratio_smallest_to_largest"] = (means[-1] / means[0] if len(means) > 1
                                                   and means[0] > 0 else None)
        if stats:
            best_h = min(stats, key=lambda h: stats[h][0])
            m0, s0 = stats[best_h]
            out[key + "_floor_begins_at"] = min(
                h for h, (m, sd) in stats.items() if m - m0 <= max(sd, s0))
    return out


def plot_sweep(cfg: SweepConfig, recs: list[dict], path: Path) -> None:
    """The MSE against the network size: each point, the means, and the study's values."""
    hs = [h for h in cfg.hidden_sizes if any(r["hidden"] == h for r in recs)]
    lines = {label: (hs, [float(np.mean([r[key] for r in recs if r["hidden"] == h]))
                          for h in hs])
             for key, label in (("plant_model_mse", "ours, in the plant model"),
                                ("mujoco_reference_model_mse", "ours, in the MuJoCo loop"))}
    study = [(h, STUDY_TABLE2[h]) for h in cfg.hidden_sizes if h in STUDY_TABLE2]
    if cfg.epochs == 500 and study:
        lines["the study (MATLAB)"] = tuple(zip(*study, strict=True))
    plots.curves(path, {f"network size sweep, {cfg.epochs} epochs, {len(cfg.seeds)} seed(s)":
                        lines}, "hidden neurons", "MSE (rad$^2$)", dpi=110)
