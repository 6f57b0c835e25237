"""The reference controller on noisy sensors, with and without the state estimator.

Run: ``python -m benchmarks.estimation`` (``--seeds N`` episodes per row, default 4, on the
held-out seeds 100000 upwards; ``--systems a,b`` the systems of the second table, default
every registered one; ``--skip-systems`` only the cart-pole table; ``--out FILE`` also writes
the rows as JSON; ``--baselines`` adds a table of the cart-pole's LQR and MPC on the raw
measurement and on the estimate; ``--no-rates``: the cart-pole table's estimators use the
measured positions only). Prints two Markdown tables:

* the cart-pole under 1 mm / 10 mm/s of sensor noise (nominal plant unbounded, |F| ≤ 1 N,
  |F| ≤ 0.3554 N, and a mismatched plant: m2 1.3 kg, L 1.05 m, viscous cart friction
  0.5 N·s/m): RMS payload error [mm] / peak commanded |F| [N] of the computed-torque
  controller on the raw measurement (the residual env's controller, a zero residual), with
  ``kalman`` and with ``kalman+disturbance`` (:class:`ctc_gym.estimation.EstimatedState`
  around the plain env, offset compensation on, :class:`ctc_gym.policies.ComputedTorquePolicy`);
* every registered system under 1 mm / 10 mm/s on its coordinates (all are lengths; the
  elastic shaft's rim points lie on a unit circle, so 1 mrad / 10 mrad/s there): its headline
  score and peak |input|, noise-free raw beside the noisy rows.

The plain env runs with ``force_scale`` = 100 × the system's default so that its action range
never clips the controller. The estimator's cost per control step is the median time of its
``step`` (predict, update, back to natural coordinates) over the episodes, in µs; the
linearisation along the reference is paid once per trajectory, at the first reset.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np

NOISE = {"position": 1e-3, "velocity": 1e-2}
CARTPOLE_CASES = {
    "nominal plant, unbounded": {},
    "nominal plant, |F| ≤ 1.0 N": {"force_limit": 1.0},
    "nominal plant, |F| ≤ 0.3554 N": {"force_limit": 0.3554},
    "m2 1.3 kg, L 1.05 m, viscous 0.5 N·s/m, unbounded": {
        "plant_params": {"m2": 1.3, "L": 1.05},
        "friction": {"viscous": 0.5},
    },
}
ESTIMATORS = ("raw", "kalman", "kalman+disturbance")
SEED = 100_000


def episodes(system: str, kwargs: dict[str, Any], estimator: Any, seeds: int) -> dict[str, float]:
    """Mean headline score, mean peak |commanded input| (before saturation) and the median
    cost of an env step [µs] over ``seeds`` episodes of the computed-torque controller: on the
    raw measurement (``estimator`` "raw": the residual env's own controller with a zero
    residual, as ``baselines.evaluate``'s ``ctc`` row) or on the estimate
    (:class:`~ctc_gym.estimation.EstimatedState` around the plain env, with
    :class:`~ctc_gym.policies.ComputedTorquePolicy`)."""
    from ctc_gym.estimation import EstimatedState
    from ctc_gym.models import get_system
    from ctc_gym.policies import ComputedTorquePolicy
    from ctc_gym.scoring import EpisodeRecorder, primary

    sys_ = get_system(system)
    scale = 100.0 * sys_.model.default_force_scale
    raw = estimator == "raw"
    costs: list[float] = []
    if raw:  # the evaluation's ctc: the residual env's controller, a zero residual
        env = gym.make(f"ctc_gym:{sys_.env_name(True)}-v1", **kwargs)
    else:
        env = EstimatedState(
            gym.make(f"ctc_gym:{sys_.env_name(False)}-v1", force_scale=scale, **kwargs), estimator
        )
        policy = ComputedTorquePolicy(env)
        inner = env.estimator.step

        def timed(*a: Any) -> Any:  # the estimator's own cost per control step
            t0 = time.perf_counter()
            out = inner(*a)
            costs.append(time.perf_counter() - t0)
            return out

        env.estimator.step = timed
    opts = env.unwrapped.options
    zero = np.zeros(opts.nominal.l)
    scores, peaks = [], []
    for s in range(seeds):
        rec = EpisodeRecorder(opts.h, opts.plant_model, opts.system)
        obs, info = env.reset(seed=SEED + s)
        rec.start(info)
        state, start, peak = None, True, 0.0
        while True:
            if raw:
                action = zero
            else:
                action, state = policy.predict(obs, state, np.array([start]))
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            rec.add(info)
            command = info["force_reference"] if raw else np.asarray(action) * scale
            peak = max(peak, float(np.abs(command).max()))
            if terminated or truncated:
                break
        scores.append(primary(rec.metrics(), sys_))
        peaks.append(peak)
    return {
        "score": float(np.mean(scores)),
        "peak": float(np.mean(peaks)),
        "step_us": 1e6 * float(np.median(costs)),
    }


def baseline_episodes(which: str, kwargs: dict[str, Any], estimator: str, seeds: int) -> dict[str, float]:
    """Mean RMS x2 error [mm] and mean peak applied |F| [N] of the cart-pole's LQR (``which`` =
    "lqr") or MPC ("mpc") over ``seeds`` episodes, on the raw measurement (``estimator`` "raw")
    or on :class:`~ctc_gym.estimation.EstimatedState` around the plain env."""
    from baselines.common import rollout
    from baselines.lqr import lqr_policy
    from baselines.mpc import MPCPolicy
    from ctc_gym.estimation import EstimatedState

    env = gym.make("ctc_gym:CartPoleNatCoord-v1", **kwargs)
    if estimator != "raw":
        env = EstimatedState(env, estimator)
    policy = lqr_policy(env) if which == "lqr" else MPCPolicy(env)
    ms = [rollout(env, policy, SEED + s).metrics() for s in range(seeds)]
    return {
        "score": float(np.mean([m["rms_x2_error_mm"] for m in ms])),
        "peak": float(np.mean([m["max_force_N"] for m in ms])),
    }


def main(argv: list[str] | None = None) -> None:
    from ctc_gym.models import REGISTRY
    from ctc_gym.scoring import score_name

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--systems", default=",".join(sorted(REGISTRY)))
    ap.add_argument("--skip-systems", action="store_true")
    ap.add_argument("--skip-cartpole", action="store_true")
    ap.add_argument("--baselines", action="store_true", help="also the cart-pole's LQR and MPC table")
    ap.add_argument("--no-rates", action="store_true", help="estimators on the measured positions only")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if not 1 <= args.seeds <= 100:
        ap.error("--seeds must be in [1, 100]")
    rows: list[dict[str, Any]] = []
    if not args.skip_cartpole:
        print(
            f"Cart-pole, sensor noise 1 mm / 10 mm/s, {args.seeds} seeds: RMS x2 error [mm] / peak |F| [N]\n"
        )
        print("| case | " + " | ".join(ESTIMATORS) + " |")
        print("|---" * (len(ESTIMATORS) + 1) + "|")
        for case, kw in CARTPOLE_CASES.items():
            cells = []
            for est in ESTIMATORS:
                setting = est if est == "raw" or not args.no_rates else {"kind": est, "rates": False}
                r = episodes("cartpole", dict(kw, sensor_noise=NOISE), setting, args.seeds)
                rows.append({"system": "cartpole", "case": case, "estimator": est, **r})
                cells.append(f"{r['score']:.3g} / {r['peak']:.3g}")
            print(f"| {case} | " + " | ".join(cells) + " |", flush=True)
    if args.baselines:
        print(
            f"\nCart-pole LQR and MPC, same noise, {args.seeds} seeds: "
            "RMS x2 error [mm] / peak applied |F| [N]\n"
        )
        print("| policy, case | " + " | ".join(ESTIMATORS) + " |")
        print("|---" * (len(ESTIMATORS) + 1) + "|")
        for which in ("lqr", "mpc"):
            for case, kw in list(CARTPOLE_CASES.items())[:3:2]:
                cells = []
                for est in ESTIMATORS:
                    r = baseline_episodes(which, dict(kw, sensor_noise=NOISE), est, args.seeds)
                    rows.append({"system": "cartpole", "case": f"{which}: {case}", "estimator": est, **r})
                    cells.append(f"{r['score']:.3g} / {r['peak']:.3g}")
                print(f"| {which}, {case} | " + " | ".join(cells) + " |", flush=True)
    if not args.skip_systems:
        print(
            f"\nEvery system, default task, sensor noise 1 mm / 10 mm/s, {args.seeds} seeds: "
            "score / peak |input|\n"
        )
        cols = ("noise-free raw",) + ESTIMATORS
        print("| system | score | " + " | ".join(cols) + " | estimator cost per step |")
        print("|---" * (len(cols) + 3) + "|")
        for system in args.systems.split(","):
            cells, cost = [], ""
            for est in cols:
                kw = {} if est == "noise-free raw" else {"sensor_noise": NOISE}
                r = episodes(system, kw, "raw" if est == "noise-free raw" else est, args.seeds)
                rows.append({"system": system, "case": "default", "estimator": est, **r})
                cells.append(f"{r['score']:.3g} / {r['peak']:.3g}")
                if est == "kalman":
                    cost = f"{r['step_us']:.0f} µs"
            print(f"| {system} | {score_name(system)} | " + " | ".join(cells) + f" | {cost} |", flush=True)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
