"""Train a reinforcement-learning controller (PPO, stable-baselines3) on the Gymnasium
environment armsim/ArmPosition-v0, export it to a numpy policy and measure it beside the PID
on held-out random steps. The logic lives in ``armsim.experiments.training_rl``.

The shipped policy was made by (509 s of training on 2 shared cores; ``--overwrite`` now it
exists):

    python scripts/train_rl.py --out controllers/rl/policies/default.json

Outputs: the policy (``NAME.json`` + ``NAME.npz``) at ``--out`` and ``training.json`` (the
configuration, the return history, the held-out table) in the run folder (``--run-dir``;
default: ``--out`` when it is a folder, else a new folder under ``runs/``). An existing
policy, or a folder that already holds files, is refused unless ``--overwrite``. Needs the
``rl`` extra (``pip install -e ".[rl]"``). Bad input exits with status 2 and one line.
"""

from __future__ import annotations

import argparse
import importlib.util
import shlex
import sys
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.cli import (
    ArgumentParser,
    check_output_dir,
    number,
    output_dir,
    run_main,
    writable_dir,
)

PROG = "train_rl.py"
INSTALL = 'this needs the rl extra: python -m pip install -e ".[rl]"'


def _int(low: int, high: int):
    return number(low, high, integer=True)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from armsim.experiments.training_rl import TRAINING_ENV, RLTrainConfig

    d = RLTrainConfig()
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=_int(1000, 10**9), default=d.total_timesteps,
                   help=f"environment steps over all arms ({d.total_timesteps})")
    p.add_argument("--envs", type=_int(1, 4096), default=d.n_envs,
                   help=f"arms in the native vector environment ({d.n_envs})")
    p.add_argument("--seed", type=_int(0, 2**32 - 1), default=d.seed,
                   help="seed of torch, the agent and the environment (0)")
    p.add_argument("--learning-rate", type=number(0, 1, low_open=True),
                   default=d.learning_rate, help=f"PPO learning rate ({d.learning_rate})")
    p.add_argument("--n-steps", type=_int(2, 100_000), default=d.n_steps,
                   help=f"PPO rollout steps per arm ({d.n_steps})")
    p.add_argument("--batch-size", type=_int(2, 10**6), default=d.batch_size,
                   help=f"PPO minibatch ({d.batch_size})")
    p.add_argument("--epochs", type=_int(1, 1000), default=d.n_epochs,
                   help=f"PPO epochs per rollout ({d.n_epochs})")
    p.add_argument("--hidden", type=_int(1, 1024), nargs="+", default=list(d.hidden),
                   help="hidden layers of actor and critic (64 64)")
    g = p.add_argument_group("environment (ArmPosition-v0 options)")
    g.add_argument("--payload-range", nargs=2, type=number(0, 100), metavar=("LO", "HI"),
                   default=(0.0, 1.0), help="payload drawn per episode, kg (0 1)")
    g.add_argument("--duration", type=number(0.02, 3600), default=10.0, metavar="S",
                   help="episode length, s (10)")
    g.add_argument("--control-dt", type=number(1e-3, 1.0), default=0.02, metavar="S",
                   help="control period, s (0.02)")
    g.add_argument("--noise-std", type=number(0, 1), default=0.0, metavar="RAD",
                   help="encoder noise, rad (0)")
    g.add_argument("--effort-weight", type=number(0, 1e3), default=0.01,
                   help="reward weight of u^2 (0.01)")
    g.add_argument("--rate-weight", type=number(0, 1e3), default=TRAINING_ENV["rate_weight"],
                   help=f"reward weight of (u - u_prev)^2, against chatter "
                        f"({TRAINING_ENV['rate_weight']}; the env's own default is 0)")
    p.add_argument("--out", type=Path, default=None,
                   help="policy NAME.json or a folder (default: a new folder in runs/)")
    p.add_argument("--run-dir", type=Path, default=None, help="folder for training.json")
    p.add_argument("--overwrite", action="store_true",
                   help="allow replacing an existing policy or a folder's files")
    p.add_argument("--threads", type=_int(1, 256), default=1,
                   help="torch threads (1 is fastest for these small networks)")
    p.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def build_config(args: argparse.Namespace):
    from armsim.experiments.training_rl import RLTrainConfig

    lo, hi = args.payload_range
    if not lo <= hi:
        raise UserError(f"--payload-range {lo:g} {hi:g}: LO must not exceed HI")
    env = {"payload_kg": (lo, hi), "duration_s": args.duration,
           "control_dt_s": args.control_dt, "noise_std_rad": args.noise_std,
           "effort_weight": args.effort_weight, "rate_weight": args.rate_weight}
    return RLTrainConfig(total_timesteps=args.timesteps, n_envs=args.envs, seed=args.seed,
                         learning_rate=args.learning_rate, n_steps=args.n_steps,
                         batch_size=args.batch_size, n_epochs=args.epochs,
                         hidden=tuple(args.hidden), env=env)


def output_paths(out: Path | None, run_dir: Path | None, overwrite: bool = False
                 ) -> tuple[Path, Path]:
    """(policy json, run folder): as train_ann.py's rules, for ``NAME.json`` policies."""
    from armsim.experiments import registry

    policy_paths = registry.trainer("rl").policy_paths
    if out is not None and out.suffix in (".json", ".npz"):
        existing = [p for p in policy_paths(out) if p.exists()]
        if existing and not overwrite:
            raise UserError(f"policy {existing[0]} already exists; pass --overwrite to "
                            f"replace it, or choose another --out")
        writable_dir(out.parent)
        if run_dir is not None:
            check_output_dir(run_dir, overwrite)
        return out, output_dir(run_dir, "rl-", overwrite)
    if out is not None:
        if run_dir is not None and run_dir.resolve() != out.resolve():
            check_output_dir(run_dir, overwrite)
        out = output_dir(out, "rl-", overwrite)
        return out / "policy.json", output_dir(run_dir, "rl-", overwrite) if run_dir else out
    run = output_dir(run_dir, "rl-", overwrite)
    return run / "policy.json", run


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = build_config(args)
    for module in ("gymnasium", "stable_baselines3"):
        if importlib.util.find_spec(module) is None:
            raise UserError(f"{module} is not installed; {INSTALL}")
    import torch

    from armsim.experiments.training_rl import train

    torch.set_num_threads(args.threads)
    policy, run_dir = output_paths(args.out, args.run_dir, args.overwrite)
    command = shlex.join(["python", "scripts/train_rl.py",
                          *(sys.argv[1:] if argv is None else argv)])
    try:
        train(cfg, policy, run_dir, progress=not args.quiet, command=command,
              evaluate=not args.no_eval)
    except KeyboardInterrupt:
        raise KeyboardInterrupt("interrupted; no policy written") from None
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
