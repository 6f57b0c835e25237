"""Smoke and behaviour tests of the baseline scripts, run in subprocesses with tiny budgets."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.common import MODEL_DIR, AgentPolicy, load_scenario, shipped_agents

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_evaluate_writes_results(tmp_path):
    from baselines.evaluate import main

    out = tmp_path / "ev"
    code = main(
        [
            "--scenarios",
            "paper,paper_saturated",
            "--policies",
            "zero,ctc",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    rows = json.loads((out / "results.json").read_text())
    assert {(r["scenario"], r["policy"]) for r in rows} == {
        ("paper", "zero"),
        ("paper", "ctc"),
        ("paper_saturated", "zero"),
        ("paper_saturated", "ctc"),
    }
    cell = {(r["scenario"], r["policy"]): r["metrics"]["rms_x2_error_mm"]["mean"] for r in rows}
    assert cell[("paper", "ctc")] == pytest.approx(0.335, abs=0.01)  # the paper's Fig. 3 run
    assert cell[("paper_saturated", "ctc")] == pytest.approx(32.9, abs=0.5)
    assert cell[("paper", "zero")] > 100
    assert "| paper |" in (out / "results.md").read_text()
    assert (out / "paper.png").stat().st_size > 10_000 and (out / "summary.png").is_file()


def test_evaluate_is_deterministic(tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"ev{k}"
        p = _run(
            "baselines.evaluate",
            "--scenarios",
            "noisy",
            "--policies",
            "ctc",
            "--episodes",
            "2",
            "--seed",
            "7",
            "--out",
            str(out),
            "--no-progress",
        )
        assert p.returncode == 0, p.stderr
        outs.append(json.loads((out / "results.json").read_text()))
    assert outs[0] == outs[1]


@pytest.mark.parametrize(
    "args, needle",
    [
        (("baselines.evaluate", "--scenarios", "moon"), "unknown scenario"),
        (("baselines.evaluate", "--policies", "does/not/exist.zip"), "not found"),
        (("baselines.evaluate", "--episodes", "0"), "--episodes"),
        (("baselines.train_residual", "--timesteps", "-5"), "--timesteps"),
        (("baselines.train_residual", "--scenario", "moon"), "unknown scenario"),
    ],
)
def test_bad_arguments_exit_nonzero_with_one_line(args, needle, capsys):
    """In-process: the module's ``main`` with the arguments, as ``python -m`` runs it."""
    import importlib

    main = importlib.import_module(args[0]).main
    try:
        code = main(list(args[1:]))
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code not in (0, None)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], err


def test_train_smoke_and_resume_continues(tmp_path):
    out = tmp_path / "run"
    p = _run(
        "baselines.train_residual",
        "--algo",
        "ppo",
        "--scenario",
        "paper_saturated",
        "--timesteps",
        "4096",
        "--seed",
        "1",
        "--out",
        str(out),
        "--no-progress",
    )
    assert p.returncode == 0, p.stderr
    for name in (
        "config.yml",
        "args.yml",
        "command.txt",
        "progress.csv",
        "best_model.zip",
        "vecnormalize.pkl",
        "best.yml",
        "checkpoints/model_4096.zip",
    ):
        assert (out / name).is_file(), name
    AgentPolicy(out)  # the pair matches its record
    p = _run(
        "baselines.train_residual",
        "--algo",
        "ppo",
        "--scenario",
        "paper_saturated",
        "--timesteps",
        "8192",
        "--seed",
        "1",
        "--out",
        str(out),
        "--resume",
        "--no-progress",
    )
    assert p.returncode == 0, p.stderr
    assert "resuming from model_4096.zip at 4096 timesteps" in p.stdout
    assert "8192 timesteps (4096 this run" in p.stdout
    assert (out / "checkpoints" / "model_8192.zip").is_file()


@pytest.mark.skipif(not shipped_agents(), reason="no shipped agents in baselines/models")
@pytest.mark.parametrize("path", shipped_agents() or ["none"])
def test_shipped_models_load_and_run(path, tmp_path):
    import gymnasium as gym
    import numpy as np
    import yaml

    from baselines.common import (
        RESIDUAL_ID,
        AgentPolicy,
        ReferenceControllerPolicy,
        load_scenario,
        rollout,
        scenario_env_id,
    )
    from ctc_gym.scoring import primary

    agent = AgentPolicy(path)
    scenario = yaml.safe_load((Path(path) / "args.yml").read_text())["scenario"]  # trained on
    kwargs = {**load_scenario(scenario), **agent.env_kwargs}
    env = gym.make(scenario_env_id(RESIDUAL_ID, kwargs), **kwargs)
    m = rollout(env, agent, seed=123).metrics()
    plain = {k: v for k, v in kwargs.items() if k != "estimator"}  # the controller alone
    ctc = rollout(gym.make(scenario_env_id(RESIDUAL_ID, plain), **plain), ReferenceControllerPolicy(), 123)
    system = agent.systems[0]
    # on the scenario it trained on, it keeps the task at least as long as the controller alone
    # (alone it may lose the vehicle sooner: the quadrotor, seed 123) and does no great harm where
    # both finish
    assert m["steps"] >= ctc.metrics()["steps"] and np.isfinite(primary(m, system))
    if m["steps"] == ctc.metrics()["steps"]:
        assert primary(m, system) < 2.0 * primary(ctc.metrics(), system)
    assert (MODEL_DIR / Path(path).name / "vecnormalize.pkl").is_file()


def test_lqr_baseline_tracks_and_refuses_other_envs():
    import gymnasium as gym
    import numpy as np

    from baselines.common import PLAIN_ID, make_policy, rollout
    from baselines.lqr import LQRTrackingPolicy

    env = gym.make(PLAIN_ID)
    m = rollout(env, make_policy("lqr", env), seed=0).metrics()
    # exact nominal feed-forward + LQR: far below the computed-torque controller's 0.335 mm
    assert m["rms_x2_error_mm"] < 0.05 and np.isfinite(m["max_force_error_N"])
    with pytest.raises(ValueError, match="CartPoleNatCoord-v1"):
        LQRTrackingPolicy(gym.make("ctc_gym:CartPoleNatCoordResidual-v1"))


def test_a_deterministic_scenario_runs_once_and_counts_for_every_seed(tmp_path):
    """Where no seed changes the episode (no drawn path, plant or noise) evaluate runs it once:
    its row equals the one of running every seed, metric for metric."""
    from baselines.evaluate import deterministic, evaluate

    assert deterministic(load_scenario("paper_saturated")) and not deterministic(load_scenario("noisy"))
    assert not deterministic(load_scenario("randomized")) and not deterministic(load_scenario("random_moves"))
    once = evaluate(["paper_saturated", "noisy"], ["ctc"], 2, 100, tmp_path / "a", progress=False)
    every = evaluate(
        ["paper_saturated", "noisy"], ["ctc"], 2, 100, tmp_path / "b", progress=False, every_episode=True
    )
    assert [r["computed_episodes"] for r in once] == [1, 2]
    assert [r["computed_episodes"] for r in every] == [2, 2]
    for a, b in zip(once, every):
        assert a["metrics"] == b["metrics"] and a["episode_scores"] == b["episode_scores"]


def test_the_mpc_table_lists_where_mpc_beats_each_agent_and_by_how_much():
    from baselines.evaluate import mpc_table

    def row(scenario, policy, mean):
        return {"scenario": scenario, "policy": policy, "score": "s", "metrics": {"s": {"mean": mean}}}

    rows = [row("a", "mpc", 1.0), row("b", "mpc", 4.0), row("a", "ctc", 9.0)]
    rows += [row("a", "agent", 2.5), row("b", "agent", 1.0), row("c", "agent", 1.0)]  # no mpc on c
    text = mpc_table(rows)
    assert "| agent | 1 of 2: a (2.5×) |" in text.splitlines()
    assert "ctc" not in text.split("|---|---|")[1]  # baselines are not agents
    assert mpc_table([row("a", "mpc", 1.0), row("a", "ctc", 2.0)]) == ""
    assert mpc_table([row("a", "agent", 1.0), row("a", "ctc", 2.0)]) == ""  # no MPC row beside it


def test_an_mpc_variant_spec_sets_its_options_and_a_bad_one_names_the_setting():
    from baselines.common import UsageError, is_baseline, make_policy, mpc_options

    assert mpc_options("mpc:block=1") == {"block": 1}
    assert mpc_options("mpc:block=2,horizon=5") == {"block": 2, "horizon": 5.0}
    assert is_baseline("mpc:block=1") and is_baseline("lqr") and not is_baseline("baselines/models/paper")
    assert make_policy("mpc:block=3").cls.keywords == {"block": 3}
    for spec, needle in [
        ("mpc:block=0", r"block must be an int in \[1, 50\]"),
        ("mpc:block=1.5", r"block must be an int in \[1, 50\]"),
        ("mpc:horizon=99", r"horizon must be a number in \[0.1, 10.0\]"),
        ("mpc:speed=2", r"keys \['block', 'horizon'\]"),
        ("mpc:block", "key=value"),
    ]:
        with pytest.raises(UsageError, match=needle):
            mpc_options(spec)


def test_evaluate_in_worker_processes_gives_the_rows_of_one_process(tmp_path):
    """--jobs 2 (spawned workers, each building its own policies) writes the same rows, in the
    same order, as one process: every metric of every episode, an agent and MPC included (MPC's
    solve times aside: they are measured)."""
    from baselines.evaluate import evaluate

    scenarios = ["shaft", "noisy"]
    policies = ["ctc", "mpc", str(MODEL_DIR / "paper")]
    one = evaluate(scenarios, policies, 1, 100000, tmp_path / "one", progress=False)
    two = evaluate(scenarios, policies, 1, 100000, tmp_path / "two", progress=False, jobs=2)
    for r in one + two:
        r.pop("solve_time_us", None)
    assert [(r["scenario"], r["policy"]) for r in one] == [(r["scenario"], r["policy"]) for r in two]
    assert len(one) == 5 and one == two  # the cart-pole's agent does not act on the shaft
