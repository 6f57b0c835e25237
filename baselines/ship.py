"""Copy a training run's best model and its records into baselines/models/<name>/.

python -m baselines.ship runs/ppo_paper_saturated_s0 --as paper_saturated

The shipped command.txt is the run's command with a portable run folder
(``--out runs/<algo>_<scenario>_s<seed>``, no ``--resume``): a sweep trial's own folder is a
temporary one of the machine that trained it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from ctc_gym._io import atomic_write_text

from .common import MODEL_DIR, PAIR_FILE

FILES = (
    "best_model.zip",
    "vecnormalize.pkl",
    PAIR_FILE,
    "env_kwargs.yml",
    "algo.txt",
    "config.yml",
    "args.yml",
    "command.txt",  # replaced by the portable command when shipped
    "eval.csv",
    "learning_curve.png",
    "attempts.txt",  # sweep trials: how often the trial started, and from which checkpoint
)


def portable_command(run_args: dict[str, Any]) -> str:
    """The ``baselines.train_residual`` command that makes the run of ``run_args`` (its args.yml)
    in ``runs/<algo>_<scenario>_s<seed>``."""
    from .train_residual import command_line

    args = argparse.Namespace(**{**run_args, "resume": False})
    args.out = f"runs/{args.algo}_{args.scenario}_s{args.seed}"
    return command_line(args)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.ship", description=__doc__)
    parser.add_argument("run", type=Path, help="a run folder of baselines.train_residual")
    parser.add_argument(
        "--as", dest="name", required=True, help="the scenario the agent is shipped for (its folder name)"
    )
    args = parser.parse_args(argv)
    missing = [f for f in FILES[:2] if not (args.run / f).is_file()]
    if missing:
        print(f"ship: error: {args.run} has no {', '.join(missing)}", file=sys.stderr)
        return 2
    dest = MODEL_DIR / args.name
    dest.mkdir(parents=True, exist_ok=True)
    for f in FILES:
        if (args.run / f).is_file():
            shutil.copy2(args.run / f, dest / f)
        elif f == PAIR_FILE and (dest / f).is_file():  # the record of the agent shipped before
            (dest / f).unlink()
    if (args.run / "args.yml").is_file():
        run_args = yaml.safe_load((args.run / "args.yml").read_text(encoding="utf-8"))
        atomic_write_text(dest / "command.txt", portable_command(run_args) + "\n")
    print(f"shipped {args.run} as {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
