"""Train a residual agent (Stable-Baselines3) on top of the paper's controller.

    python -m baselines.train_residual --algo {ppo,sac,td3} --scenario NAME --timesteps N
                                       --seed S --out DIR [--resume] [--hp YAML] [--env-kwargs YAML]

Hyper-parameters: configs/train/<algo>.yaml (``default`` block, then the env id's, then the
scenario's, then ``--hp``; ``--env-kwargs`` last). The run folder DIR holds config.yml, args.yml,
command.txt, env_kwargs.yml, algo.txt, progress.csv (SB3's log), eval.csv and learning_curve.png
(the primary score on validation seeds during training), checkpoints/ and, best by validation
score, best_model.zip with its vecnormalize.pkl. ``--resume`` continues from the latest
checkpoint to the same total number of timesteps. Seeds: training sub-env i of seed S uses
1000·S + i; validation episodes use 90000 + j; the held-out test seeds of
``baselines.evaluate`` (100000 +) are never touched.
"""

from __future__ import annotations

import argparse
import copy
import csv
import glob
import os
import re
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from ctc_gym._io import atomic_path, atomic_write_text
from ctc_gym.scoring import PRIMARY, summarize

from .common import RESIDUAL_ID, ROOT, UsageError, load_scenario, rollout

ALGOS = ("ppo", "sac", "td3")
VALIDATION_SEED = 90_000
#: Keys of configs/train/*.yaml read by this script itself (the others go to the SB3 class).
_RUN_KEYS = {
    "n_envs",
    "policy",
    "normalize",
    "eval_freq",
    "eval_episodes",
    "checkpoint_freq",
    "env_kwargs",
    "action_noise_std",
}
_SB3_KEYS = {
    "ppo": {
        "n_steps",
        "batch_size",
        "n_epochs",
        "learning_rate",
        "gamma",
        "gae_lambda",
        "clip_range",
        "ent_coef",
        "max_grad_norm",
        "policy_kwargs",
        "vf_coef",
    },
    "sac": {
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "train_freq",
        "gradient_steps",
        "policy_kwargs",
        "ent_coef",
    },
    "td3": {
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "train_freq",
        "gradient_steps",
        "policy_kwargs",
    },
}


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, val in extra.items():
        out[key] = {**out[key], **val} if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def load_hyperparams(algo: str, scenario: str) -> dict[str, Any]:
    """configs/train/<algo>.yaml: the ``default`` block, then the env id's, then the scenario's
    (mappings such as ``env_kwargs`` are merged key by key)."""
    path = ROOT / "configs" / "train" / f"{algo}.yaml"
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    hp = copy.deepcopy(data.get("default", {}))
    for block in (data.get(RESIDUAL_ID) or {}, (data.get("scenarios") or {}).get(scenario) or {}):
        hp = _merge(hp, block)
    return hp


def _save_atomic(obj, path: Path, method: str = "save") -> None:
    with atomic_path(path) as tmp:
        getattr(obj, method)(tmp)


Reporter = Callable[[dict[str, Any]], None]


class _Trainer:
    """One training run. ``reporter`` (used by ``baselines.sweep``) is called after every
    validation and every checkpoint with ``timesteps``, ``validation_score`` (the latest, or
    None), ``best_validation_score`` and ``checkpoint`` (the step count of a checkpoint saved
    just now in ``out/checkpoints``, or None)."""

    def __init__(self, args: argparse.Namespace, reporter: Reporter | None = None) -> None:
        self.args = args
        self.out = Path(args.out)
        self.reporter = reporter
        self.hp = load_hyperparams(args.algo, args.scenario)
        if getattr(args, "hp", None):
            unknown = sorted(set(args.hp) - _SB3_KEYS[args.algo] - _RUN_KEYS)
            if unknown:
                raise UsageError(
                    f"--hp: unknown key(s) {', '.join(unknown)} for {args.algo}; allowed: "
                    + ", ".join(sorted(_SB3_KEYS[args.algo] | _RUN_KEYS))
                )
            self.hp = _merge(self.hp, args.hp)
        self.resumed_from = 0
        self.timesteps = 0
        if args.env_kwargs:  # command-line overrides, recorded in config.yml and env_kwargs.yml
            self.hp = _merge(self.hp, {"env_kwargs": args.env_kwargs})
        self.env_kwargs = {**load_scenario(args.scenario), **(self.hp.get("env_kwargs") or {})}

    def make_vec_env(self, seed: int):
        """The native vector env (all sub-envs in one compiled call) behind SB3's VecEnv API."""
        from stable_baselines3.common.vec_env import VecMonitor

        from ctc_gym.sb3 import NativeVecEnv

        venv = NativeVecEnv(int(self.hp.get("n_envs", 1)), residual=True, **self.env_kwargs)
        venv.seed(1000 * seed)
        return VecMonitor(venv)

    def build(self, venv):
        from stable_baselines3 import PPO, SAC, TD3
        from stable_baselines3.common.noise import NormalActionNoise

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[self.args.algo]
        kwargs = {k: v for k, v in self.hp.items() if k in _SB3_KEYS[self.args.algo]}
        if self.args.algo == "td3":
            std = float(self.hp.get("action_noise_std", 0.1))
            kwargs["action_noise"] = NormalActionNoise(np.zeros(1), std * np.ones(1))
        return cls(
            self.hp.get("policy", "MlpPolicy"), venv, seed=self.args.seed, device="cpu", verbose=0, **kwargs
        )

    def validate(self, model, vecnorm) -> float:
        """Mean primary score of the current deterministic policy on validation seeds."""
        env = gym.make(RESIDUAL_ID, **self.env_kwargs)

        class _P:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                o = vecnorm.normalize_obs(np.asarray(obs, dtype=np.float64)[None])[0]
                a, _ = model.predict(o.astype(np.float32), deterministic=True)
                return a, state

        eps = [
            rollout(env, _P(), VALIDATION_SEED + j).metrics()
            for j in range(int(self.hp.get("eval_episodes", 2)))
        ]
        return summarize(eps)[PRIMARY]["mean"]

    def run(self) -> int:
        import numba
        import torch
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import configure
        from stable_baselines3.common.vec_env import VecNormalize

        torch.set_num_threads(1)  # steady when other runs share the cores
        numba.set_num_threads(1)  # the env batch is small: one thread (see SimBatch.step_all)
        args, out, hp = self.args, self.out, self.hp
        ckpt_dir = out / "checkpoints"
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yml", yaml.safe_dump(hp, sort_keys=True))
        atomic_write_text(out / "args.yml", yaml.safe_dump(vars(args), sort_keys=True))
        atomic_write_text(out / "command.txt", command_line(args) + "\n")
        atomic_write_text(out / "env_kwargs.yml", yaml.safe_dump(hp.get("env_kwargs") or {}, sort_keys=True))
        atomic_write_text(out / "algo.txt", args.algo + "\n")
        venv = self.make_vec_env(args.seed)
        norm = hp.get("normalize") or {}
        latest = latest_checkpoint(ckpt_dir) if args.resume else None
        if args.resume and latest is None:
            print(f"train_residual: no checkpoint in {ckpt_dir}; starting from scratch", file=sys.stderr)
        if latest is not None:
            steps, model_path, norm_path = latest
            vecnorm = VecNormalize.load(str(norm_path), venv)
            from stable_baselines3 import PPO, SAC, TD3

            cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[args.algo]
            model = cls.load(str(model_path), env=vecnorm, device="cpu")
            buf = ckpt_dir / f"replay_buffer_{steps}.pkl"
            if buf.is_file() and hasattr(model, "load_replay_buffer"):
                model.load_replay_buffer(str(buf))
            print(f"resuming from {model_path.name} at {model.num_timesteps} timesteps")
            self.resumed_from = int(model.num_timesteps)
        else:
            vecnorm = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)), **norm)
            model = self.build(vecnorm)
        model.set_logger(configure(str(out), ["csv"]))
        trainer = self
        eval_freq = int(hp.get("eval_freq", 25000))
        ckpt_freq = int(hp.get("checkpoint_freq", 50000))
        eval_csv = out / "eval.csv"

        class _Callback(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.best = read_best(eval_csv)
                self.next_eval = (model.num_timesteps // eval_freq + 1) * eval_freq
                self.next_ckpt = (model.num_timesteps // ckpt_freq + 1) * ckpt_freq

            def _on_step(self) -> bool:
                n = self.model.num_timesteps
                score = saved = None
                if n >= self.next_eval:
                    self.next_eval += eval_freq
                    score = trainer.validate(self.model, vecnorm)
                    append_eval(eval_csv, n, score)
                    if score < self.best:
                        self.best = score
                        _save_atomic(self.model, out / "best_model.zip")
                        _save_atomic(vecnorm, out / "vecnormalize.pkl")
                    plot_learning_curve(eval_csv, out / "learning_curve.png", args)
                if n >= self.next_ckpt:
                    self.next_ckpt += ckpt_freq
                    save_checkpoint(self.model, vecnorm, ckpt_dir, n)
                    saved = n
                if trainer.reporter is not None and (score is not None or saved is not None):
                    trainer.reporter(
                        {
                            "timesteps": n,
                            "validation_score": score,
                            "best_validation_score": self.best,
                            "checkpoint": saved,
                        }
                    )
                return True

        remaining = int(args.timesteps) - int(model.num_timesteps)
        t0 = time.perf_counter()
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=_Callback(),
                reset_num_timesteps=latest is None,
                progress_bar=not args.no_progress,
            )
        save_checkpoint(model, vecnorm, ckpt_dir, model.num_timesteps)
        if not (out / "best_model.zip").is_file():  # no validation yet: the final model
            _save_atomic(model, out / "best_model.zip")
            _save_atomic(vecnorm, out / "vecnormalize.pkl")
        wall = time.perf_counter() - t0
        self.timesteps = int(model.num_timesteps)
        print(
            f"trained {args.algo} on {args.scenario}: {model.num_timesteps} timesteps "
            f"({max(remaining, 0)} this run, {max(remaining, 0) / max(wall, 1e-9):.0f} steps/s "
            f"wall clock); best validation {PRIMARY} = {read_best(eval_csv):.4g}"
        )
        return 0


def command_line(args: argparse.Namespace) -> str:
    """The command that makes (or continues) this run, from its arguments (also for sweep trials,
    which call :class:`_Trainer` directly)."""
    parts = ["python -m baselines.train_residual", f"--algo {args.algo}", f"--scenario {args.scenario}"]
    parts += [f"--timesteps {args.timesteps}", f"--seed {args.seed}", f"--out {shlex.quote(str(args.out))}"]
    for flag, val in (("--hp", getattr(args, "hp", None)), ("--env-kwargs", args.env_kwargs)):
        if val:
            parts.append(f"{flag} {shlex.quote(yaml.safe_dump(val, default_flow_style=True).strip())}")
    return " ".join(parts) + (" --resume" if args.resume else "")


def save_checkpoint(model, vecnorm, ckpt_dir: Path, steps: int) -> None:
    _save_atomic(vecnorm, ckpt_dir / f"vecnormalize_{steps}.pkl")
    if hasattr(model, "save_replay_buffer") and getattr(model, "replay_buffer", None) is not None:
        _save_atomic(model, ckpt_dir / f"replay_buffer_{steps}.pkl", "save_replay_buffer")
    _save_atomic(model, ckpt_dir / f"model_{steps}.zip")  # last: its presence marks completion


def latest_checkpoint(ckpt_dir: Path) -> tuple[int, Path, Path] | None:
    found = []
    for p in glob.glob(str(ckpt_dir / "model_*.zip")):
        m = re.search(r"model_(\d+)\.zip$", p)
        norm = ckpt_dir / f"vecnormalize_{m.group(1)}.pkl" if m else None
        if m and norm.is_file():
            found.append((int(m.group(1)), Path(p), norm))
    return max(found) if found else None


def read_best(eval_csv: Path) -> float:
    if not eval_csv.is_file():
        return float("inf")
    with open(eval_csv, encoding="utf-8") as fh:
        scores = [float(r["score"]) for r in csv.DictReader(fh)]
    return min(scores) if scores else float("inf")


def append_eval(eval_csv: Path, steps: int, score: float) -> None:
    rows = []
    if eval_csv.is_file():
        with open(eval_csv, encoding="utf-8") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["timesteps"]) < steps]
    rows.append({"timesteps": steps, "score": score})
    text = "timesteps,score\n" + "".join(f"{r['timesteps']},{float(r['score']):.6g}\n" for r in rows)
    atomic_write_text(eval_csv, text)


def plot_learning_curve(eval_csv: Path, path: Path, args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(eval_csv, encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    x = [int(r["timesteps"]) for r in rows]
    y = [float(r["score"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, y, "o-")
    ax.set_xlabel("timesteps")
    ax.set_ylabel(f"validation {PRIMARY}")
    ax.set_yscale("log")
    ax.set_title(f"{args.algo} on {args.scenario}, seed {args.seed}")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _yaml_mapping(text: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"not YAML: {exc}") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError(f"must be a YAML mapping; got {text!r}")
    return data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.train_residual",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algo", choices=ALGOS, default="ppo")
    parser.add_argument("--scenario", default="paper_saturated")
    parser.add_argument("--timesteps", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="run folder (default runs/<algo>_<scenario>_s<seed>)")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint")
    parser.add_argument(
        "--env-kwargs",
        type=_yaml_mapping,
        default=None,
        metavar="YAML",
        help='extra environment arguments, e.g. "{residual_scale: 3.0}"',
    )
    parser.add_argument(
        "--hp",
        type=_yaml_mapping,
        default=None,
        metavar="YAML",
        help='hyper-parameter overrides, e.g. "{learning_rate: 1.0e-4, n_envs: 4}"',
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        if args.timesteps <= 0:
            raise UsageError(f"--timesteps must be > 0; got {args.timesteps}")
        if args.seed < 0 or 1000 * args.seed + 1000 > VALIDATION_SEED:
            raise UsageError(f"--seed must be in [0, {VALIDATION_SEED // 1000 - 1}]; got {args.seed}")
        load_scenario(args.scenario)
        if args.out is None:
            args.out = os.path.join("runs", f"{args.algo}_{args.scenario}_s{args.seed}")
        return _Trainer(args).run()
    except UsageError as exc:
        print(f"train_residual: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
