"""baselines.sweep (Ray Tune) and baselines.aggregate (rliable): config validation, the
statistics against rliable and known answers, and real sweeps on a local Ray — a tiny one, one
whose trial fails once, and one interrupted and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

try:  # optional ("ctc-gym[sweep]"): the tests that use rliable skip without it (importorskip below)
    from rliable import library as rly
    from rliable import metrics as rly_metrics
except ImportError:
    rly = rly_metrics = None

from baselines.aggregate import at_most_profile, iqm_with_ci, profiles, summarize_trials
from baselines.common import ROOT, UsageError
from baselines.sweep import load_sweep
from ctc_gym.scoring import PRIMARY

TINY = ROOT / "configs" / "sweeps" / "tiny.yaml"


def _config(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load(TINY.read_text())
    data.update(changes)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _sweep(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "baselines.sweep", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# ---------------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"colour": "red"}, "colour"),
        ({"algos": ["dqn"]}, "algos"),
        ({"scenarios": ["moon"]}, "scenarios"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"seeds": [-1]}, "seeds"),
        ({"timesteps": -5}, "timesteps.default"),
        ({"timesteps": {"nowhere": 10, "default": 5}}, "timesteps.nowhere"),
        ({"hyperparams": {"learning_rte": 1e-3}}, "hyperparams.learning_rte"),
        ({"hyperparams": {"learning_rate": {"loguniform": [0.0, 1e-3]}}}, "hyperparams.learning_rate"),
        ({"hyperparams": {"n_epochs": {"grid": []}}}, "hyperparams.n_epochs"),
        ({"evaluation": {"episodes": 0}}, "evaluation.episodes"),
        ({"evaluation": {"seed": 5}}, "evaluation.seed"),
        ({"resources": {"cpu": -1}}, "resources.cpu"),
        ({"max_failures": -1}, "max_failures"),
        ({"env_kwargs": {"force_limit": 0.3}}, "env_kwargs.force_limit"),
        ({"num_samples": 3}, "num_samples"),
    ],
)
def test_bad_sweep_config_names_the_field(tmp_path, changes, needle):
    with pytest.raises(UsageError, match=needle.replace(".", r"\.")):
        load_sweep(_config(tmp_path, **changes))


def test_shipped_sweep_config_is_valid_with_five_seeds():
    spec = load_sweep(ROOT / "configs" / "sweeps" / "shipped.yaml")
    assert len(spec["seeds"]) >= 5
    import yaml

    from baselines.common import load_scenario, scenario_system
    from ctc_gym.models import DEFAULT_SYSTEM

    def cartpole(folder):  # the sweep selected the cart-pole's agents; the other systems' are one run each
        scenario = yaml.safe_load((folder / "args.yml").read_text())["scenario"]
        return scenario_system(load_scenario(scenario)) == DEFAULT_SYSTEM

    shipped = sorted(p.name for p in (ROOT / "baselines" / "models").iterdir() if p.is_dir() and cartpole(p))
    assert set(shipped) - {"generalist"} <= set(spec["scenarios"])  # the specialists
    assert len(shipped) >= 7 and "crane" not in shipped
    generalist = load_sweep(ROOT / "configs" / "sweeps" / "generalist.yaml")
    assert len(generalist["seeds"]) >= 5 and generalist["scenarios"] == ["randomized"]


def test_max_concurrent_is_refused_on_resume(tmp_path):
    p = _sweep("--config", str(TINY), "--out", str(tmp_path / "out"), "--resume", "--max-concurrent", "1")
    assert p.returncode == 2 and "--max-concurrent" in p.stderr, p.stderr


def test_sweep_cli_bad_config_exits_with_one_line(tmp_path):
    p = _sweep("--config", str(_config(tmp_path, seeds=[0, 0])), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "seeds" in lines[0], p.stderr


# ---------------------------------------------------------------------------------- statistics


@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_iqm_known_answer_and_equal_to_rliable():
    pytest.importorskip("rliable")
    scores = np.arange(1.0, 9.0)[:, None]  # 8 runs, 1 task: IQM = mean(3, 4, 5, 6) = 4.5
    iqm, lo, hi = iqm_with_ci({"a": scores}, reps=5000, seed=3)["a"]
    assert iqm == pytest.approx(4.5, abs=1e-12)
    assert lo < iqm < hi
    # rliable draws its bootstrap from numpy's global generator whatever random_state says:
    # seed that too (as iqm_with_ci does), and leave it as it was.
    saved = np.random.get_state()
    np.random.seed(3)
    try:
        point, ci = rly.get_interval_estimates(
            {"a": scores},
            lambda x: np.array([rly_metrics.aggregate_iqm(x)]),
            reps=5000,
            random_state=np.random.RandomState(3),
        )
    finally:
        np.random.set_state(saved)
    assert (iqm, lo, hi) == pytest.approx((point["a"][0], ci["a"][0, 0], ci["a"][1, 0]), abs=1e-12)
    # identical runs: nothing to resample, the interval collapses onto the point
    iqm, lo, hi = iqm_with_ci({"b": np.full((5, 2), 2.5)}, reps=500)["b"]
    assert iqm == lo == hi == 2.5


def test_bootstrap_follows_its_seed_not_the_global_state():
    pytest.importorskip("rliable")
    # rliable draws from numpy's global generator; our seed must decide the interval anyway
    x = np.random.default_rng(1).normal(size=(7, 2))
    a = iqm_with_ci({"x": x}, reps=3000, seed=4)["x"]
    np.random.seed(123)
    np.random.rand(10)
    state = np.random.get_state()
    b = iqm_with_ci({"x": x}, reps=3000, seed=4)["x"]
    c = iqm_with_ci({"x": x}, reps=3000, seed=5)["x"]
    assert a == b and a[1:] != c[1:] and a[0] == c[0]
    assert np.array_equal(np.random.get_state()[1], state[1])  # the caller's global state is restored


def test_bootstrap_is_stratified_by_task():
    pytest.importorskip("rliable")
    # Task 0 scores ~1, task 1 scores ~100: resampling runs *within* tasks keeps every replicate
    # half from each task, so the IQM's interval stays strictly between the two levels.
    rng = np.random.default_rng(0)
    mat = np.stack([1 + 0.01 * rng.standard_normal(6), 100 + 0.01 * rng.standard_normal(6)], axis=1)
    iqm, lo, hi = iqm_with_ci({"x": mat}, reps=4000)["x"]
    assert iqm == pytest.approx(rly_metrics.aggregate_iqm(mat))
    assert 1.1 < lo <= iqm <= hi < 99.9


def test_at_most_profile_and_bands():
    pytest.importorskip("rliable")
    taus = np.array([0.5, 2.0, 2.5, 10.0])
    np.testing.assert_allclose(
        at_most_profile(np.array([[1.0], [2.0], [3.0], [4.0]]), taus), [0, 0.5, 0.5, 1]
    )
    prof, cis = profiles({"a": np.array([[1.0], [2.0], [3.0], [4.0]])}, taus, reps=500)
    np.testing.assert_allclose(prof["a"], [0, 0.5, 0.5, 1])
    assert np.all(cis["a"][0] <= prof["a"] + 1e-12) and np.all(prof["a"] <= cis["a"][1] + 1e-12)


def test_summary_selects_by_validation_and_normalises_by_the_controller():
    pytest.importorskip("rliable")
    trials = [
        {"scenario": "s", "algo": "ppo", "seed": k, "metrics": {PRIMARY: v}, "best_validation_score": bv}
        for k, v, bv in [(0, 4.0, 3.0), (1, 1.0, 9.0), (2, 2.0, 1.0), (3, 3.0, 5.0)]
    ]
    summ = summarize_trials(trials, {"s": 4.0}, reps=500)
    (row,) = summ["rows"]
    assert row["seeds"] == [0, 1, 2, 3]
    assert row["iqm"] == pytest.approx(2.5)  # mean of the middle two of 1, 2, 3, 4
    assert row["selected_seed"] == 2  # best validation, although seed 1 has the best held-out score
    (norm,) = summ["normalized"]
    assert norm["iqm"] == pytest.approx(2.5 / 4.0)
    assert norm["fraction_better_than_ctc"] == pytest.approx(0.75)
    with pytest.raises(ValueError, match="finite"):
        iqm_with_ci({"x": np.array([[1.0], [np.nan]])})


def test_summary_lists_mpc_and_the_physical_limit_as_rows_of_their_scenario():
    pytest.importorskip("rliable")
    from baselines.aggregate import summary_markdown

    trials = [
        {"scenario": sc, "algo": "ppo", "seed": k, "metrics": {PRIMARY: v}, "best_validation_score": v}
        for sc in ("a", "b")
        for k, v in enumerate((1.0, 2.0))
    ]
    summ = summarize_trials(trials, {"a": 4.0, "b": 8.0}, reps=200)
    summ["baselines"] = {"mpc": {"a": 3.25}, "limit": {"a": [1.5, 2.5], "b": [0.75, 0.75]}}
    lines = summary_markdown(summ, "t").splitlines()
    rows = [ln for ln in lines if ln.startswith("| a |") or ln.startswith("| b |")]
    assert {r.split(" | ")[1] for r in rows} == {f"`{PRIMARY}` [mm]"}  # the metric and its unit
    assert [r.split(" | ")[2] for r in rows] == [
        "ppo",
        "MPC (baseline)",
        "physical limit (open-loop optimum)",
        "ppo",
        "physical limit (open-loop optimum)",
    ]
    assert "| 3.25 |" in rows[1] and "| 1.5 – 2.5 |" in rows[2] and "| 0.75 |" in rows[4]


def test_summary_scores_each_scenario_by_its_own_metric():
    """Trials record their headline metric (``score``): one per system, each row with its unit."""
    pytest.importorskip("rliable")
    from baselines.aggregate import summary_markdown

    trials = [
        {
            "scenario": "cart",
            "algo": "ppo",
            "seed": k,
            "metrics": {PRIMARY: v, "other": 0.0},
            "score": PRIMARY,
        }
        for k, v in enumerate((1.0, 2.0))
    ] + [
        {
            "scenario": "rotor",
            "algo": "ppo",
            "seed": k,
            "metrics": {PRIMARY: 9.0, "rms_scaled_output_error": v},
        }
        | {"score": "rms_scaled_output_error"}
        for k, v in enumerate((0.25, 0.5))
    ]
    summ = summarize_trials(trials, {"cart": 4.0, "rotor": 1.0}, reps=200)
    assert summ["metric"] == "per scenario"
    cart, rotor = summ["rows"]
    assert (cart["metric"], cart["unit"], cart["scores"]) == (PRIMARY, "mm", [1.0, 2.0])
    assert (rotor["metric"], rotor["unit"], rotor["scores"]) == ("rms_scaled_output_error", "1", [0.25, 0.5])
    text = summary_markdown(summ, "t")
    assert "| rotor | `rms_scaled_output_error` [1] | ppo |" in text
    with pytest.raises(ValueError, match="different metrics"):
        summarize_trials([trials[0], dict(trials[1], score="rms_scaled_output_error")], {}, reps=200)


# ---------------------------------------------------------------------------------- real sweeps


def _trials(out: Path) -> list[dict]:
    return json.loads((out / "trials.json").read_text())


@pytest.mark.expensive
def test_tiny_sweep_on_local_ray(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    out = tmp_path / "sweep"
    p = _sweep("--config", str(TINY), "--out", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metric"] == PRIMARY
    (row,) = summary["rows"]
    assert row["seeds"] == [0, 1]
    for key in ("iqm", "ci_low", "ci_high", "median", "ctc", "selected_seed"):
        assert key in row
    assert row["ci_low"] <= row["iqm"] <= row["ci_high"]
    assert "95 % CI" in (out / "summary.md").read_text()
    assert (out / "performance_profiles.png").stat().st_size > 10_000
    trials = _trials(out)
    assert len(trials) == 2 and all(t["timesteps"] == 512 and t["attempts"] == 1 for t in trials)
    # the trial's scores are baselines.evaluate's, under the same names
    from baselines.evaluate import evaluate

    rows = evaluate(["paper"], [trials[0]["model"]], 1, 100_000, tmp_path / "ev", progress=False)
    assert set(trials[0]["metrics"]) == set(rows[0]["metrics"])
    assert trials[0]["metrics"][PRIMARY] == pytest.approx(rows[0]["metrics"][PRIMARY]["mean"], rel=1e-12)
    assert row["ctc"] == pytest.approx(0.335, abs=0.001)  # the paper's controller, same episode


@pytest.mark.expensive
def test_trial_that_fails_once_is_retried_from_its_checkpoint(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    out = tmp_path / "sweep"
    p = _sweep("--config", str(_config(tmp_path, seeds=[0], inject_failure=True)), "--out", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    assert "injected failure after checkpoint 256" in p.stdout + p.stderr
    (trial,) = _trials(out)
    assert trial["attempts"] == 2
    assert trial["resumed_from"] == 256 and trial["timesteps"] == 512
    lines = (Path(trial["model"]) / "attempts.txt").read_text().splitlines()
    assert "from scratch" in lines[0] and "from checkpoint at 256 steps" in lines[1]


@pytest.mark.expensive
def test_interrupted_sweep_resumes_without_rerunning_finished_trials(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    out = tmp_path / "sweep"
    cfg = _config(tmp_path, seeds=[0, 1, 2], max_concurrent_trials=1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "baselines.sweep", "--config", str(cfg), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.time() + 300

    def started() -> list[str]:  # results logged so far, one text per trial
        return [r.read_text() for r in (out / "tune").glob("ppo_paper_s*/result.json") if r.stat().st_size]

    # One trial at a time: once a second trial has reported, the first has finished.
    while time.time() < deadline and not (len(started()) >= 2 and any('"held_out"' in r for r in started())):
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep ended before it could be interrupted"
    os.kill(proc.pid, signal.SIGINT)
    log, _ = proc.communicate(timeout=300)
    assert proc.returncode == 1, log[-3000:]
    assert "continue with --resume" in log
    # One or two finished trials: usually seed 0 (and seed 1 if it finished during the graceful
    # stop); on a loaded machine a trial that failed and waits for its retry (max_failures) can
    # leave a later seed the finished one, so they are matched by name below, not by position.
    first = _trials(out)
    assert 1 <= len(first) < 3, [t["seed"] for t in first]
    stamps = [(Path(t["model"]) / "best_model.zip").stat().st_mtime_ns for t in first]

    other = tmp_path / "other"
    other.mkdir()
    p = _sweep(
        "--config",
        str(_config(other, seeds=[0, 1, 2, 3], max_concurrent_trials=1)),
        "--out",
        str(out),
        "--resume",
    )
    assert p.returncode == 2 and "differs" in p.stderr and "seeds" in p.stderr, p.stderr[-2000:]
    p = _sweep("--config", str(cfg), "--out", str(out), "--resume")
    assert p.returncode == 0, p.stderr[-3000:]
    trials = _trials(out)
    assert [t["seed"] for t in trials] == [0, 1, 2]
    assert all(t["timesteps"] == 512 for t in trials)
    by_name = {t["name"]: t for t in trials}
    for before, stamp in zip(first, stamps):  # finished trials did not run again
        after = by_name[before["name"]]
        assert after["attempts"] == before["attempts"]
        assert after["metrics"] == before["metrics"]
        assert (Path(after["model"]) / "best_model.zip").stat().st_mtime_ns == stamp
    assert len(json.loads((out / "timing.json").read_text())) == 2


@pytest.mark.expensive
def test_sweep_joins_an_existing_cluster_and_ships_the_project(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    # A Ray "cluster" of one node, started apart from the sweep; the sweep joins it by address
    # and its workers import the project from Ray's runtime environment, not from this checkout.
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    head = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, ray; ray.init(address='local', num_cpus=2, include_dashboard=False, "
            "object_store_memory=100 * 2**20); print(ray.get_runtime_context().gcs_address, flush=True); "
            "sys.stdin.read(); ray.shutdown()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        address = head.stdout.readline().strip()
        assert address, "the head did not start"
        out = tmp_path / "sweep"
        p = subprocess.run(
            [sys.executable, "-m", "baselines.sweep", "--config", str(_config(tmp_path, seeds=[0]))]
            + ["--out", str(out), "--address", address],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
        )
        assert p.returncode == 0, p.stderr[-3000:]
        (trial,) = _trials(out)
        assert trial["timesteps"] == 512
        assert Path(trial["code"]) != ROOT and "runtime_resources" in trial["code"], trial["code"]
    finally:
        head.stdin.close()
        head.wait(timeout=60)


def test_the_library_and_the_single_run_scripts_import_neither_ray_nor_rliable():
    code = (
        "import sys, ctc_gym, ctc_gym.envs.vector, ctc_gym.sb3, baselines.evaluate, "
        "baselines.train_residual; "
        "bad = [m for m in ('ray', 'rliable', 'arch') if m in sys.modules]; print(bad); sys.exit(bool(bad))"
    )
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
