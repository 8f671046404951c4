"""Benchmarks, measured side by side in one run (medians of repeats).

    python scripts/bench.py               # all benchmarks, a few minutes
    python scripts/bench.py --repeats 7   # more repeats
    python scripts/bench.py --only scaling peers

Writes bench.json (the table and a manifest) to --out (default: a new timestamped folder
under runs/; a folder that already holds files is refused unless --overwrite), as every
script does.

Ratios are computed within this run only: these machines vary about 20 % from run to run.
Tables: the single-arm and batched loops, renders and training ("main"); threads
1..cores for batched PID at N = 256 and 1024, timed in turn, then at N = 256 the machine's
ceiling (as many independent processes as threads against one) and the threads' speed-up
as a fraction of it ("scaling"); with
gym-electric-motor installed (``pip install -e '.[peers]'``), its DC-motor speed-control
environment beside our loop ("peers").
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

TABLES = ("main", "scaling", "peers")
# the single-arm coupled loops of the main table: controller -> what the row calls it
COUPLED = (("pid", "PID"), ("ann-mrc", "ann-mrc (the study's ANN)"),
           ("ann", "ann (neural feedforward)"),
           ("ctff-adaptive", "ctff-adaptive (adaptive computed torque)"),
           ("ann-adaptive", "ann-adaptive (adaptive neural feedforward)"))


def median_rate(fn, units: float, repeats: int) -> float:
    """Median of units/second over ``repeats`` calls of fn (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(units / (time.perf_counter() - t0))
    return statistics.median(rates)


def controller(name: str, n_arms: int = 1, **options):
    """A registered controller at the default 1 ms period and 24 V supply."""
    from controllers import registry

    return registry.make_controller(name, 1e-3, 24.0, n_arms, options)


def bare_loop(steps: int):
    """The engine's limit from Python: mj_step of the single-arm model in a tight loop."""
    import mujoco

    from armsim.plant import Plant

    sim = Plant()
    m, d = sim.model, sim.data

    def loop():
        step = mujoco.mj_step
        for _ in range(steps):
            step(m, d)

    return loop


def bench_bare(steps: int, repeats: int) -> float:
    return median_rate(bare_loop(steps), steps, repeats)


def single_run(controller, steps: int):
    """A function running one arm ``steps`` steps under ``controller`` (a step reference)."""
    from armsim.params import SimConfig
    from armsim.plant import Plant
    from armsim.references import StepReference

    sim = Plant(config=SimConfig(duration_s=steps * 1e-3))
    ref = StepReference(0.0, 0.5, 0.1)
    return lambda: sim.run(controller, ref)


def _single(controller, steps: int, repeats: int) -> float:
    return median_rate(single_run(controller, steps), steps, repeats)


def bench_pid(steps: int, repeats: int) -> float:
    return _single(controller("pid"), steps, repeats)


def batch_run(n_arms: int, steps: int, threads: int, processes: bool = False):
    """A function running N arms (shards of ``armsim.shards``) ``steps`` steps, a PID on
    every arm, the shards in ``threads`` threads (or worker processes)."""
    import numpy as np

    from armsim.params import SimConfig
    from armsim.shards import ShardedPlant
    from controllers import registry

    cfg = SimConfig(duration_s=steps * 1e-3)
    sim = ShardedPlant(config=cfg, n_arms=n_arms, threads=threads, processes=processes)
    refs = np.full((cfg.n_steps, n_arms), 0.5)
    ctrls = [registry.make_controller("pid", 1e-3, 24.0, s.stop - s.start) for s in sim.slices]
    return lambda: sim.run(ctrls, refs)


def bench_batch(n_arms: int, steps: int, repeats: int, threads: int = 1) -> float:
    """Arm-steps per second of N arms in batched models, a PID on every arm."""
    return median_rate(batch_run(n_arms, steps, threads), steps * n_arms, repeats)


def bench_scaling(sizes: list[int], steps: int, repeats: int, max_threads: int
                  ) -> dict[tuple, float]:
    """Arm-steps per second at each N of ``sizes`` with 1..max_threads threads and, from 2 on,
    as many worker processes (key (N, k, "processes")), and of the bare single-arm loop (key
    (1, 0)), every configuration timed in turn in each repeat."""
    import mujoco

    from armsim.plant import Plant

    def n_steps(n: int) -> int:
        return max(1000, 16 * steps // n)

    fns = {(n, t, "threads"): batch_run(n, n_steps(n), t) for n in sizes
           for t in range(1, max_threads + 1)}
    fns |= {(n, t, "processes"): batch_run(n, n_steps(n), t, processes=True) for n in sizes
            for t in range(2, max_threads + 1)}
    units = {k: n_steps(k[0]) * k[0] for k in fns}
    bare = Plant()

    def bare_loop():
        m, d, step = bare.model, bare.data, mujoco.mj_step
        for _ in range(steps):
            step(m, d)

    fns[(1, 0)], units[(1, 0)] = bare_loop, steps
    for fn in fns.values():
        fn()
    times: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: units[k] / statistics.median(v) for k, v in times.items()}


CEILING_WORKER = """
import sys, time
from armsim.experiments.bench import batch_run
fn = batch_run(int(sys.argv[1]), int(sys.argv[2]), 1)
fn()
print("ready", flush=True)
for _ in sys.stdin:
    t0 = time.perf_counter()
    fn()
    print(time.perf_counter() - t0, flush=True)
"""


def bench_ceiling(n_arms: int, steps: int, repeats: int, processes: int = 2) -> float:
    """The machine's ceiling for ``processes`` workers: the summed arm-steps per second of
    that many independent processes, each running the one-thread batched PID of N arms at
    once, over one such process alone (each repeat times the one, then all of them; the
    median of the ratios). Nothing is shared between them (no GIL, no pool, no pickling),
    so no scheme of threads or workers can beat it on this machine."""
    import os
    import subprocess
    import sys

    import armsim

    root = str(Path(armsim.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [root, *filter(None, [os.environ.get("PYTHONPATH")])]), "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", CEILING_WORKER, str(n_arms), str(steps)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
             for _ in range(processes)]
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("a ceiling worker did not start")

        def timed(group) -> list[float]:
            for p in group:
                p.stdin.write("run\n")
                p.stdin.flush()
            return [float(p.stdout.readline()) for p in group]

        ratios = []
        for _ in range(repeats):
            (alone,) = timed(procs[:1])
            together = timed(procs)
            ratios.append(sum(alone / t for t in together))
        return statistics.median(ratios)
    finally:
        for p in procs:
            p.stdin.close()
            p.wait(30)


def bench_peer(steps: int, repeats: int) -> dict | None:
    """gym-electric-motor's DC-motor speed-control environment (``Cont-SC-PermExDc-v0``):
    steps per second and its step (s), or None if it is not installed."""
    try:
        import gym_electric_motor as gem
    except ImportError:
        return None
    env = gem.make("Cont-SC-PermExDc-v0")
    env.reset(seed=0)
    action = env.action_space.sample() * 0 + 0.5

    def loop():
        for _ in range(steps):
            out = env.step(action)
            if out[2] or out[3]:
                env.reset()

    rate = median_rate(loop, steps, repeats)
    return {"rate": rate, "dt_s": float(env.unwrapped.physical_system.tau)}


def median_rates(fns: dict, units, repeats: int) -> dict:
    """Median units/second of each fn, the fns called in turn in every repeat (after one
    warm-up round), so that drifts of the machine's speed hit them alike. ``units``: one
    number for all, or a dict by name."""
    for fn in fns.values():
        fn()
    rates: dict = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            u = units[name] if isinstance(units, dict) else units
            rates[name].append(u / (time.perf_counter() - t0))
    return {name: statistics.median(r) for name, r in rates.items()}


def bench_render(frames: int, repeats: int) -> dict[str, float]:
    """Off-screen render + H.264 encode at 640x480, frames per second, of the same frames with
    the on-screen text, without it, and with the text and the live plot strip."""
    import tempfile

    from armsim.params import SimConfig
    from armsim.plant import Plant
    from armsim.references import StepReference
    from armsim.render import render_video

    sim = Plant(config=SimConfig(duration_s=frames / 30.0))
    traj = sim.run(controller("pid"), StepReference(0.0, 1.0, 0.2))
    with tempfile.TemporaryDirectory() as tmp:
        def video(**kw):
            return lambda: render_video(sim, traj, f"{tmp}/b.mp4", 30.0, 640, 480, label="PID",
                                        **kw)

        return median_rates({"text": video(), "none": video(overlay=False),
                             "text + plot": video(live_plot=True)}, frames, repeats)


def bench_envs(n_arms: int, steps: int, repeats: int) -> tuple[float, float] | None:
    """Arm-steps per second (one step: one 20 ms control period) of ArmPosition-v0 in its
    native vector environment (N arms per mj_step) and in ``SyncVectorEnv`` over N single
    environments, both made by ``gymnasium.make_vec``, the same actions, timed in
    alternating chunks (medians over repeats). None without gymnasium (the rl extra)."""
    try:
        import gymnasium as gym
    except ImportError:
        return None
    import numpy as np

    from armsim.envs import ENV_ID, register

    register()
    envs = [gym.make_vec(ENV_ID, num_envs=n_arms, vectorization_mode=mode)
            for mode in ("vector_entry_point", "sync")]
    acts = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, n_arms, 1)).astype(np.float32)
    chunk = 10  # the two alternate every 10 steps, so both see the same machine load
    rates: list[list[float]] = [[], []]
    for rep in range(repeats + 1):  # the first round warms up
        spent = [0.0, 0.0]
        for env in envs:
            env.reset(seed=rep)
        for c in range(0, steps, chunk):
            for i, env in enumerate(envs):
                t0 = time.perf_counter()
                for a in acts[c:c + chunk]:
                    env.step(a)
                spent[i] += time.perf_counter() - t0
        if rep:
            for out, t in zip(rates, spent, strict=True):
                out.append(steps * n_arms / t)
    for env in envs:
        env.close()
    return statistics.median(rates[0]), statistics.median(rates[1])


WARM_UP = """
import time
from controllers import registry
from armsim.params import SimConfig
from armsim.plant import Plant
from armsim.references import StepReference
cfg, ref = SimConfig(duration_s=0.01), StepReference(0.0, 0.5, 0.005)
one, two = Plant(config=cfg), Plant(config=cfg, n_arms=2)
ctrls = [(p, registry.make_controller(name, 1e-3, 24.0, p.n_arms, {}))
         for name in ("pid", "pid2dof", "ann", "ann-mrc") for p in (one, two)]
t0 = time.perf_counter()
for plant, c in ctrls:
    c.compute(0.0, 0.1, 0.0)
    plant.run(c, ref)
one.reset()
one.step(1.0)
print(time.perf_counter() - t0)
"""


def bench_compile() -> tuple[float, float]:
    """Seconds the compiled kernels cost a fresh process (``armsim.jit``): with an empty
    numba cache (a fresh clone's first run: the compile) and then with the cache it left (every
    later run), each the first calls of every built-in law (one arm and two, Python and the
    compiled loop), imports excluded. The cache is a temporary folder (NUMBA_CACHE_DIR), so
    this clone's own cache is untouched."""
    import os
    import subprocess
    import sys
    import tempfile

    root = str(Path(__file__).resolve().parents[2])
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache,
               "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
        times = [float(subprocess.run([sys.executable, "-c", WARM_UP], env=env, check=True,
                                      capture_output=True, text=True,
                                      cwd=root).stdout.split()[-1]) for _ in range(2)]
    return times[0], times[1]


def bench_profile(repeats: int) -> dict[str, tuple[float, float]]:
    """Where a compiled rollout's step goes: (wall us per step, of it ``mj_step``'s own us per
    step by MuJoCo's timer) for one arm under PID and ann and a 128-arm shard under PID,
    the best of ``repeats`` runs."""
    import mujoco
    import numpy as np

    from armsim.params import SimConfig
    from armsim.plant import Plant
    from armsim.references import StepReference

    timer = mujoco.mjtTimer.mjTIMER_STEP
    out = {}
    for n, name, secs in ((1, "pid", 5.0), (1, "ann", 5.0), (128, "pid", 0.5)):
        sim = Plant(config=SimConfig(duration_s=secs), n_arms=n)
        c, ref = controller(name, n), StepReference(0.0, 0.5, 0.1)
        sim.run(c, ref)
        best = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            sim.run(c, ref)  # reset zeroes MuJoCo's timers
            wall = time.perf_counter() - t0
            if best is None or wall < best[0]:
                best = (wall, float(np.ravel(sim.data.timer[timer].duration)[0]))
        k = sim.config.n_steps
        out[f"N={n} {name}"] = (best[0] / k * 1e6, best[1] / k * 1e6)
    return out


def bench_ann_epoch(repeats: int) -> float:
    """Seconds per controller-training epoch at the default settings."""
    from armsim.training.ann_mrc.train import time_controller_epoch

    return statistics.median(time_controller_epoch() for _ in range(repeats))


def run(args) -> dict[str, tuple[float, str, float]]:
    """Every benchmark row: name -> (value, unit, ratio to the bare loop of this run)."""
    r, st = args.repeats, args.steps
    rows: dict[str, tuple[float, str, float]] = {}
    if "main" in args.only:
        cold, cached = bench_compile()
        rows["compile: first calls of every built-in law, empty numba cache (a fresh clone)"] = (
            cold, "s", math.nan)
        rows["compile: the same, cached (every later run)"] = (cached, "s", math.nan)
    bare = bench_bare(st, r)
    rows["bare mj_step loop, one arm"] = (bare, "steps/s", 1.0)
    if "main" in args.only:
        main_rows(rows, args)
    if "scaling" in args.only:
        rates = bench_scaling(args.scaling_sizes, st, r, args.threads)
        bare = rates.pop((1, 0))
        rows["bare mj_step loop, one arm (timed in turn with the scaling table)"] = (
            bare, "steps/s", 1.0)
        for (n, t, how), rate in rates.items():
            what = f"{t} thread(s)" if how == "threads" else f"{t} worker processes"
            rows[f"scaling: batched PID, N={n}, {what}"] = (rate, "arm-steps/s", rate / bare)
        for (n, t, how), rate in rates.items():
            if t > 1:
                what = "threads" if how == "threads" else "worker processes"
                rows[f"scaling: speed-up, N={n}, {t} {what} / 1 thread"] = (
                    rate / rates[(n, 1, "threads")], "ratio", math.nan)
        if args.threads > 1:  # at the first size (256 by default: the target's)
            t = args.threads
            for n in args.scaling_sizes[:1]:
                ceiling = bench_ceiling(n, max(1000, 16 * st // n), r, t)
                rows[f"ceiling: N={n}, {t} independent processes / 1 (summed arm-steps/s)"] = (
                    ceiling, "ratio", math.nan)
                speedup = rates[(n, t, "threads")] / rates[(n, 1, "threads")]
                rows[f"scaling: N={n}, {t} threads' speed-up / the {t}-process ceiling"] = (
                    speedup / ceiling, "fraction", math.nan)
    if "peers" in args.only:
        peer_rows(rows, st, r)
    return rows


def peer_rows(rows: dict, steps: int, repeats: int) -> None:
    """gym-electric-motor beside our coupled PID loop, per step and per simulated second."""
    peer = bench_peer(max(1000, steps // 10), repeats)
    if peer is None:
        print("gym-electric-motor is not installed (pip install -e '.[peers]'): no peer rows")
        return
    ours = bench_pid(steps, repeats)
    rows["gym-electric-motor Cont-SC-PermExDc-v0, steps"] = (peer["rate"], "steps/s", math.nan)
    rows["gym-electric-motor Cont-SC-PermExDc-v0, simulated time"] = (
        peer["rate"] * peer["dt_s"], f"s per s (step {peer['dt_s'] * 1e3:g} ms)", math.nan)
    rows["ours, coupled loop PID (same run), steps"] = (ours, "steps/s", math.nan)
    rows["ours, coupled loop PID (same run), simulated time"] = (ours * 1e-3,
                                                                 "s per s (step 1 ms)",
                                                                 math.nan)
    rows["ours / gym-electric-motor, steps"] = (ours / peer["rate"], "ratio", math.nan)
    rows["ours / gym-electric-motor, simulated time"] = (ours * 1e-3 / (peer["rate"]
                                                                       * peer["dt_s"]),
                                                         "ratio", math.nan)


def main_rows(rows: dict, args) -> None:
    """The main table. The single-arm and batched loops are timed in turn with a bare loop of
    their own (every configuration once per repeat), so their ratios see the same machine."""
    r, st = args.repeats, args.steps
    fns = {"bare": bare_loop(st)}
    units: dict = {"bare": st}
    for name, _ in COUPLED:
        fns[name], units[name] = single_run(controller(name), st), st
    for n in args.batch_sizes:
        k = max(500, 16 * st // max(16, n))
        fns[n], units[n] = batch_run(n, k, args.threads), k * n
    rates = median_rates(fns, units, r)
    bare = rates["bare"]
    rows["bare mj_step loop, one arm (timed in turn with the loops below)"] = (bare, "steps/s",
                                                                               1.0)
    for name, what in COUPLED:
        rows[f"coupled loop, {what}"] = (rates[name], "steps/s", rates[name] / bare)
    for n in args.batch_sizes:
        rows[f"batched PID, N={n}, {args.threads} thread(s)"] = (rates[n], "arm-steps/s",
                                                                  rates[n] / bare)
    for what, (wall, step) in bench_profile(r).items():
        rows[f"profile, {what}: one physics step of the compiled rollout"] = (wall, "us",
                                                                             math.nan)
        rows[f"profile, {what}: of it in mj_step (MuJoCo's timer)"] = (step, "us", math.nan)
    rows["real-time factor, 10 s episode, one arm PID"] = (
        bench_pid(10000, max(1, r // 2)) * 1e-3, "x real time", math.nan)
    big = max(args.batch_sizes)
    rows[f"real-time factor, 10 s episode, N={big} batched PID"] = (
        bench_batch(big, 10000, 1, args.threads) * 1e-3, "arm-seconds per s", math.nan)
    envs = bench_envs(args.env_arms, 200, r)
    if envs is not None:
        n = args.env_arms
        rows[f"ArmPosition-v0 native VectorEnv, {n} arms"] = (envs[0], "arm-steps/s (20 ms)",
                                                               math.nan)
        rows[f"ArmPosition-v0 SyncVectorEnv of {n} envs"] = (envs[1], "arm-steps/s (20 ms)",
                                                              math.nan)
        rows[f"native / SyncVectorEnv, {n} arms"] = (envs[0] / envs[1], "x", math.nan)
    render = bench_render(90, r)
    rows["render + encode, 640x480, no overlays"] = (render["none"], "frames/s", math.nan)
    rows["render + encode, 640x480, with on-screen text"] = (render["text"], "frames/s", math.nan)
    rows["render + encode, 640x480, text + live plot"] = (render["text + plot"], "frames/s",
                                                          math.nan)
    rows["render + encode, text / no overlays"] = (render["text"] / render["none"], "ratio",
                                                   math.nan)
    rows["render + encode, text + live plot / no overlays"] = (
        render["text + plot"] / render["none"], "ratio", math.nan)
    rows["ANN controller training (default size)"] = (bench_ann_epoch(min(r, 3)), "s/epoch",
                                                       math.nan)
