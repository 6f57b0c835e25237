"""Copy a training run's best model and its records into baselines/models/<name>/.

python -m baselines.ship runs/ppo_paper_saturated_s0 --as paper_saturated
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from .common import MODEL_DIR

FILES = (
    "best_model.zip",
    "vecnormalize.pkl",
    "env_kwargs.yml",
    "algo.txt",
    "config.yml",
    "args.yml",
    "command.txt",
    "eval.csv",
    "learning_curve.png",
    "attempts.txt",  # sweep trials: how often the trial started, and from which checkpoint
)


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
    print(f"shipped {args.run} as {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
