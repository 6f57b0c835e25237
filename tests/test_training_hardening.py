"""Bad input, damaged agent folders, interrupted writes and resumes of the training scripts."""

import csv
import hashlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines import train_residual as tr
from baselines.common import MODEL_DIR, AgentPolicy, UsageError

ROOT = Path(__file__).resolve().parents[1]
#: Shipped agents not named after the scenario they were trained on (a system's agent is named
#: after the system).
TRAINED_ON = {
    "generalist": "randomized",
    "crane": "crane_randomized",
    "uav": "uav_randomized",
    "shaft": "shaft_randomized",
    "acroboter": "acroboter_randomized",
}
#: A PPO recipe small enough for tests: 256 steps per update, a checkpoint every update.
TINY = "{n_steps: 32, batch_size: 64, n_epochs: 1, eval_freq: 512, eval_episodes: 1, checkpoint_freq: 256}"


def _train(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "baselines.train_residual", "--no-progress", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _one_line_error(p, needle):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, p.stderr[-2000:]
    assert len(lines) == 1 and needle in lines[0], p.stderr[-2000:]


# ------------------------------------------------------------------ bad input: nothing written


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--env-kwargs", "{residual_scale: -1}"], "residual_scale"),
        (["--env-kwargs", "{no_such_argument: 1}"], "no_such_argument"),
        (["--env-kwargs", "[1, 2]"], "--env-kwargs"),
        (["--env-kwargs", "{a: [1"], "--env-kwargs"),
        (["--hp", "{n_envs: 0}"], "n_envs"),
        (["--hp", "{n_envs: abc}"], "n_envs"),
        (["--hp", "{learning_rate: -3.0e-4}"], "learning_rate"),
        (["--hp", "{batch_size: 0}"], "batch_size"),
        (["--hp", "{eval_freq: 0}"], "eval_freq"),
        (["--hp", "{checkpoint_freq: 0}"], "checkpoint_freq"),
        (["--hp", "{no_such_key: 1}"], "no_such_key"),
        (["--scenario", "../paper"], "unknown scenario"),
        (["--scenario", "../scenarios/paper"], "unknown scenario"),  # a real file, outside the names
        (["--algo", "td3", "--hp", "{noise_std: 0.1}"], "noise_type"),
        (["--timesteps", "abc"], "--timesteps"),
        (["--hp", "{validation_scenarios: {no_such: 1}}"], "validation_scenarios"),
        (["--hp", "{validation_scenarios: {paper: 0}}"], "validation_scenarios"),
        (["--hp", "{validation_scenarios: {paper: 65}}"], "validation_scenarios"),
        (["--hp", "{validation_scenarios: {shaft: 1}}"], "validation_scenarios: shaft"),
        (["--hp", "{validation: no_harm}"], "validation_scenarios"),
    ],
)
def test_bad_input_is_one_line_before_anything_is_written(extra, needle, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["--algo", "ppo", "--scenario", "paper", "--timesteps", "512", "--out", str(out), "--no-progress"]
    try:
        code = tr.main(argv + extra)
    except SystemExit as exc:  # argparse's own checks (types), with the script's one-line error
        code = exc.code
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2
    assert len(err) == 1 and needle in err[0] and err[0].startswith("train_residual: error:"), err
    assert not out.exists()


def test_bad_config_file_names_the_file_and_key(tmp_path, monkeypatch):
    text = (ROOT / "configs" / "train" / "ppo.yaml").read_text().replace("n_envs: 8", "n_envs: 0")
    (tmp_path / "ppo.yaml").write_text(text)
    monkeypatch.setattr(tr, "TRAIN_CONFIG_DIR", tmp_path)
    args = tr.build_parser().parse_args(["--scenario", "paper", "--out", str(tmp_path / "run")])
    with pytest.raises(UsageError, match=r"ppo\.yaml: n_envs must be an integer in \[1, 1024\]; got 0"):
        tr._Trainer(args)
    (tmp_path / "ppo.yaml").write_text("default: {n_envs: 8}\n")  # the layout the zoo refuses
    with pytest.raises(UsageError, match="CartPoleNatCoordResidual-v1"):
        tr._Trainer(args)


@settings(max_examples=60, deadline=None)
@given(
    key=st.sampled_from(["n_envs", "batch_size", "eval_freq", "checkpoint_freq", "n_steps", "n_epochs"]),
    value=st.one_of(st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=3), st.booleans()),
)
def test_integer_fields_accept_exactly_positive_integers(key, value):
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    hp = {key: value} if key == "n_envs" else {key: value, "n_envs": 8}  # n_steps * n_envs >= 2
    if ok:
        tr.check_hyperparams("ppo", hp, "--hp")
    else:
        with pytest.raises(UsageError, match=key):
            tr.check_hyperparams("ppo", hp, "--hp")


def test_ppo_needs_two_steps_per_update():
    with pytest.raises(UsageError, match=r"n_steps \* n_envs must be >= 2"):
        tr.check_hyperparams("ppo", {"n_steps": 1, "n_envs": 1}, "--hp")


@settings(max_examples=60, deadline=None)
@given(
    value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2, 2), st.text(max_size=3))
)
def test_learning_rate_accepts_exactly_finite_positive_numbers(value):
    ok = isinstance(value, (int, float)) and value == value and abs(value) != float("inf") and value > 0
    if ok:
        tr.check_hyperparams("sac", {"learning_rate": value}, "--hp")
    else:
        with pytest.raises(UsageError, match="learning_rate"):
            tr.check_hyperparams("sac", {"learning_rate": value}, "--hp")


# ------------------------------------------------------------------ damaged agent folders


@pytest.fixture
def agent(tmp_path):
    dest = tmp_path / "agent"
    shutil.copytree(MODEL_DIR / "paper", dest)
    return dest


def _garbage(p):
    p.write_bytes(b"this is not what you think it is\n" * 8)


def _truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _empty(p):
    p.write_bytes(b"")


@pytest.mark.parametrize(
    "name, damage",
    [
        ("best_model.zip", _garbage),
        ("best_model.zip", _truncate),
        ("best_model.zip", _empty),
        ("vecnormalize.pkl", _garbage),
        ("vecnormalize.pkl", _truncate),
        ("vecnormalize.pkl", _empty),
        ("algo.txt", lambda p: p.write_text("dqn\n")),
        ("env_kwargs.yml", lambda p: p.write_text("residual_scale: [0.2\n")),
        ("env_kwargs.yml", lambda p: p.write_text("- 1\n- 2\n")),
        ("env_kwargs.yml", lambda p: p.write_text("residual_scale: -1\n")),
        ("env_kwargs.yml", lambda p: p.write_text("no_such_argument: 1\n")),
    ],
)
def test_damaged_agent_folder_is_a_one_line_error_naming_the_file(agent, name, damage):
    damage(agent / name)
    with pytest.raises(UsageError) as info:
        AgentPolicy(agent)
    msg = str(info.value)
    assert name in msg and "\n" not in msg


def test_evaluate_on_a_damaged_agent_exits_2_with_one_line(agent):
    _truncate(agent / "best_model.zip")
    p = subprocess.run(
        [sys.executable, "-m", "baselines.evaluate", "--scenarios", "paper", "--policies", str(agent)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    _one_line_error(p, "best_model.zip")


def test_agent_without_its_statistics_is_refused(agent):
    """config.yml says the model was trained normalised: running it without them is wrong."""
    (agent / "vecnormalize.pkl").unlink()
    with pytest.raises(UsageError, match="vecnormalize.pkl"):
        AgentPolicy(agent)


def test_the_agent_folder_docs_say_loading_runs_pickles():
    assert "pickle" in AgentPolicy.__doc__
    assert "An agent folder is code: loading it runs pickles" in (MODEL_DIR / "README.md").read_text()


# ------------------------------------------------------------------ the best model/statistics pair


class _Saver:
    def __init__(self, payload: bytes, fail: bool = False) -> None:
        self.payload, self.fail = payload, fail

    def save(self, path) -> None:
        Path(path).write_bytes(self.payload)
        if self.fail:
            raise KeyboardInterrupt  # a death between the model and its statistics


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_save_best_writes_the_pair_as_one_unit(tmp_path):
    tr.save_best(_Saver(b"model 1"), _Saver(b"stats 1"), tmp_path, 100)
    record = yaml.safe_load((tmp_path / "best.yml").read_text())
    assert record["timesteps"] == 100
    assert record["best_model.zip"] == _digest(tmp_path / "best_model.zip")
    assert record["vecnormalize.pkl"] == _digest(tmp_path / "vecnormalize.pkl")
    with pytest.raises(KeyboardInterrupt):
        tr.save_best(_Saver(b"model 2"), _Saver(b"stats 2", fail=True), tmp_path, 200)
    assert (tmp_path / "best_model.zip").read_bytes() == b"model 1"  # the old pair, untouched
    assert (tmp_path / "vecnormalize.pkl").read_bytes() == b"stats 1"
    assert yaml.safe_load((tmp_path / "best.yml").read_text()) == record
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.yml", "best_model.zip", "vecnormalize.pkl"]


def test_a_pair_that_does_not_match_its_record_is_refused(base_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    AgentPolicy(run)  # the pair as written loads
    shutil.copy2(run / "checkpoints" / "vecnormalize_256.pkl", run / "vecnormalize.pkl")
    with pytest.raises(UsageError, match="vecnormalize.pkl: not the file best.yml records"):
        AgentPolicy(run)


# ------------------------------------------------------------------ runs, resumes, interrupts


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    """PPO on paper for 1024 steps: checkpoints at 256, 512, 768, 1024; 4 rows in progress.csv."""
    out = tmp_path_factory.mktemp("base") / "run"
    p = _train("--scenario", "paper", "--timesteps", "1024", "--seed", "2", "--hp", TINY, "--out", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    return out


def _progress_steps(run: Path) -> list[int]:
    with open(run / "progress.csv", encoding="utf-8") as fh:
        return [int(float(r["time/total_timesteps"])) for r in csv.DictReader(fh)]


def _resume(run: Path, timesteps: int, *extra: str):
    return _train(
        "--scenario", "paper", "--timesteps", str(timesteps), "--seed", "2", "--hp", TINY,
        "--out", str(run), "--resume", *extra,
    )  # fmt: skip


def test_resume_appends_to_progress_csv(base_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    assert _progress_steps(run) == [256, 512, 768, 1024]
    p = _resume(run, 1536)
    assert p.returncode == 0, p.stderr[-3000:]
    assert _progress_steps(run) == [256, 512, 768, 1024, 1280, 1536]


def test_resume_falls_back_to_the_newest_loadable_checkpoint(base_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    _truncate(run / "checkpoints" / "model_1024.zip")
    p = _resume(run, 1280)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "model_1024.zip does not load" in p.stderr and "Traceback" not in p.stderr
    assert "falling back to model_768.zip" in p.stdout
    assert "resuming from model_768.zip at 768 timesteps" in p.stdout
    assert _progress_steps(run) == [256, 512, 768, 1024, 1280]  # 1024 trained again
    assert (run / "checkpoints" / "model_1280.zip").is_file()


def test_stale_temp_files_are_removed_on_the_next_run(base_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    stale = [run / "checkpoints" / ".model_1280.zip.k2j4h6g8.zip", run / ".best_model.zip.a1b2c3d4.zip"]
    for p in stale:
        p.write_bytes(b"half a zip")
    keep = run / "checkpoints" / "notes.txt"
    keep.write_text("mine")
    p = _resume(run, 1024)  # nothing left to train: only the clean-up and the final checkpoint
    assert p.returncode == 0, p.stderr[-3000:]
    assert not any(s.exists() for s in stale) and keep.is_file()
    assert not [f for f in (run / "checkpoints").iterdir() if f.name.startswith(".")]


def test_resume_with_another_algo_refuses_before_writing(base_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    names = ["algo.txt", "config.yml", "args.yml", "command.txt", "env_kwargs.yml", "progress.csv"]
    before = {n: (run / n).read_bytes() for n in names}
    p = _train(
        "--algo",
        "sac",
        "--scenario",
        "paper",
        "--timesteps",
        "2048",
        "--seed",
        "2",
        "--out",
        str(run),
        "--resume",
    )
    _one_line_error(p, "ppo run (algo.txt)")
    p = _train("--scenario", "friction", "--timesteps", "2048", "--seed", "2", "--out", str(run), "--resume")
    _one_line_error(p, "scenario 'paper'")
    assert {n: (run / n).read_bytes() for n in names} == before


def test_sigint_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    out = tmp_path / "run"
    hp = "{n_steps: 32, batch_size: 64, n_epochs: 1, eval_freq: 1000000, checkpoint_freq: 1000000}"
    cmd = [sys.executable, "-m", "baselines.train_residual", "--no-progress", "--scenario", "paper"]
    cmd += ["--timesteps", "1000000", "--seed", "4", "--hp", hp, "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (out / "progress.csv").is_file() or len(_progress_steps(out)) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "training did not start"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert "interrupted at" in stderr
    saved = sorted(int(p.stem.split("_")[1]) for p in (out / "checkpoints").glob("model_*.zip"))
    assert saved and saved[-1] >= 512  # at least the two updates logged before the signal
    assert (out / "checkpoints" / f"vecnormalize_{saved[-1]}.pkl").is_file()
    assert not [f for f in (out / "checkpoints").iterdir() if f.name.startswith(".")]


# ------------------------------------------------------------------ the shipped recipes


def _shipped_commands() -> dict[str, str]:
    return {
        d.name: (d / "command.txt").read_text().strip() for d in sorted(MODEL_DIR.iterdir()) if d.is_dir()
    }


@pytest.mark.parametrize("name", sorted(_shipped_commands()))
def test_shipped_command_reproduces_the_agents_recipe(name):
    """command.txt is a command anyone can run, with the seed, scenario and length of the agent's
    run (args.yml) and the hyper-parameters it was trained with (config.yml)."""
    folder = MODEL_DIR / name
    argv = shlex.split(_shipped_commands()[name])
    assert argv[:3] == ["python", "-m", "baselines.train_residual"]
    args = tr.build_parser().parse_args(argv[3:])
    assert not args.resume and not Path(args.out).is_absolute() and args.out.startswith("runs/")
    recorded = yaml.safe_load((folder / "args.yml").read_text())
    for key in ("algo", "scenario", "seed", "timesteps"):
        assert getattr(args, key) == recorded[key], key
    assert args.algo == (folder / "algo.txt").read_text().strip()
    assert args.scenario == TRAINED_ON.get(name, name)  # a specialist is named after its scenario
    hp = dict(tr._Trainer(args).hp)
    assert hp.pop("n_timesteps") == recorded["timesteps"]
    config = yaml.safe_load((folder / "config.yml").read_text())
    assert config.pop("n_timesteps", recorded["timesteps"]) == recorded["timesteps"]  # newer runs record it
    assert hp == config
    from baselines.common import load_scenario, scenario_system

    own = yaml.safe_load((folder / "env_kwargs.yml").read_text()) or {}
    assert scenario_system(own) == scenario_system(load_scenario(args.scenario))  # acts on its system only


def test_train_shipped_sh_runs_the_shipped_commands():
    text = (ROOT / "baselines" / "train_shipped.sh").read_text()
    assert "/tmp/" not in text
    calls, batch, batches = {}, 0, {}  # a batch: the runs started together, up to a `wait`
    for line in text.splitlines():
        if line.startswith("run runs/"):
            words = shlex.split(line.rstrip(" &"))
            calls[words[1]] = words[2:]
            batches[words[1]] = batch
        batch += line.strip() == "wait"
    expected = {}
    for command in _shipped_commands().values():
        argv = shlex.split(command)[3:]
        out = argv.index("--out")
        expected[argv[out + 1]] = argv[:out] + argv[out + 2 :]
    assert {k: calls.get(k) for k in expected} == expected
    # the other runs are first stages that shipped agents train on from (init_from: runs/...),
    # each in a batch that ends before the agent that starts from it starts
    firsts = set()
    for d in (d for d in MODEL_DIR.iterdir() if d.is_dir()):
        start = (yaml.safe_load((d / "config.yml").read_text()) or {}).get("init_from") or ""
        if start.startswith("runs/"):
            argv = shlex.split((d / "command.txt").read_text())
            assert batches[start] < batches[argv[argv.index("--out") + 1]]
            firsts.add(start)
    assert set(calls) - set(expected) == firsts
    assert os.access(ROOT / "baselines" / "train_shipped.sh", os.R_OK)


def test_ship_copies_the_pair_record_and_writes_a_portable_command(base_run, tmp_path, monkeypatch):
    from baselines import ship

    run = tmp_path / "trial" / "run"  # as in a sweep trial: the run folder is somewhere temporary
    shutil.copytree(base_run, run)
    monkeypatch.setattr(ship, "MODEL_DIR", tmp_path / "models")
    assert ship.main([str(run), "--as", "paper"]) == 0
    dest = tmp_path / "models" / "paper"
    assert (dest / "best.yml").read_bytes() == (run / "best.yml").read_bytes()
    command = (dest / "command.txt").read_text().strip()
    argv = shlex.split(command)
    assert argv[:3] == ["python", "-m", "baselines.train_residual"] and "--resume" not in argv
    args = tr.build_parser().parse_args(argv[3:])
    assert (args.algo, args.scenario, args.timesteps, args.seed) == ("ppo", "paper", 1024, 2)
    assert args.out == "runs/ppo_paper_s2" and args.hp == yaml.safe_load(TINY)
    AgentPolicy(dest)
