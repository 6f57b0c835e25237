"""The bundled configs: found by name from any folder, and shipped in the wheel."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from ctc_gym import configs
from ctc_gym.config import Config
from ctc_gym.reproduce import CONFIG_DIR, csv_text, default_configs, simulate

ROOT = Path(__file__).resolve().parents[1]
CASES = {"paper", "paper_saturated", "crane_hoist"}
SCENARIOS = {"paper", "paper_saturated", "payload_heavy", "friction", "random_moves", "hard"}


def test_bundled_cases_and_scenarios_are_listed():
    assert CASES <= set(configs.case_names())
    assert SCENARIOS <= set(configs.scenario_names())
    on_disk = {p.stem for p in (ROOT / "ctc_gym" / "configs").glob("*.yaml")}
    assert set(configs.case_names()) == on_disk
    assert not (ROOT / "configs" / "paper.yaml").exists()  # one copy only: the package's


def test_case_by_name_equals_case_by_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the repository: names must not depend on the folder
    for name in CASES:
        by_name = Config.from_yaml(name)
        assert by_name.to_dict() == Config.from_yaml(CONFIG_DIR / f"{name}.yaml").to_dict()
        assert by_name.to_dict() == configs.load(name).to_dict()
        assert configs.read_text(name) == (CONFIG_DIR / f"{name}.yaml").read_text(encoding="utf-8")
    assert configs.load("paper_saturated").plant["force_limit"] == pytest.approx(0.3554)
    assert [c.name for c in default_configs()] == ["unbounded", "saturated"]


def test_a_local_file_is_still_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.yaml").write_text("name: mine\ncontroller: {h: 0.005}\n")
    assert Config.from_yaml("mine.yaml").h == 0.005
    with pytest.raises(FileNotFoundError, match="bundled case.*paper_saturated"):
        Config.from_yaml("paper_saturatd")
    with pytest.raises(FileNotFoundError, match="unknown case"):
        configs.read_text("moon")


def test_scenarios_load_as_env_kwargs():
    from baselines.common import load_scenario, scenario_names

    assert set(scenario_names()) == set(configs.scenario_names())
    assert configs.scenario("paper") == {}
    assert configs.scenario("paper_saturated")["force_limit"] == pytest.approx(0.3554)
    assert load_scenario("hard") == configs.scenario("hard")
    with pytest.raises(FileNotFoundError, match="unknown scenario"):
        configs.scenario("moon")


def _readme_block(title: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.S)[1]


def _build_wheel(tmp_path: Path) -> Path:
    """Build the wheel from a copy of the sources (the build leaves nothing in the repository)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", "*.pyc")
    shutil.copytree(ROOT / "ctc_gym", src / "ctc_gym", ignore=ignore)
    dist = tmp_path / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist)]
    proc = subprocess.run([*cmd, "."], cwd=src, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = dist.glob("ctc_gym-*.whl")
    return wheel


@pytest.mark.expensive
def test_wheel_ships_the_configs_and_reproduce_runs_from_anywhere(tmp_path):
    wheel = _build_wheel(tmp_path)
    names = set(zipfile.ZipFile(wheel).namelist())
    for case in CASES:
        assert f"ctc_gym/configs/{case}.yaml" in names
    for scen in SCENARIOS:
        assert f"ctc_gym/configs/scenarios/{scen}.yaml" in names
    site = tmp_path / "site"
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr

    work = tmp_path / "elsewhere"  # neither the repository nor the install
    work.mkdir()
    env = dict(os.environ, PYTHONPATH=str(site), MPLBACKEND="Agg")
    env.pop("PYTHONSAFEPATH", None)

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, *args], cwd=work, env=env, capture_output=True, text=True, timeout=900
        )

    where = run("-c", "import ctc_gym; print(ctc_gym.__file__)")
    assert where.returncode == 0 and where.stdout.strip().startswith(str(site)), where.stdout + where.stderr

    proc = run("-m", "ctc_gym", "reproduce", "--out", "out", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    out = work / "out"
    assert sorted(p.name for p in out.iterdir()) == ["reproduce.json", "saturated.csv", "unbounded.csv"]
    payload = json.loads((out / "reproduce.json").read_text())
    assert payload["cases"]["unbounded"]["max_abs_x2_error_m"] <= 1.2e-3
    assert 0.09 <= payload["cases"]["saturated"]["max_abs_x2_error_m"] <= 0.11
    for cfg in default_configs():  # the same bytes as the sources in the repository give
        expected = csv_text(simulate(cfg).columns).encode("utf-8")
        assert (out / f"{cfg.name}.csv").read_bytes() == expected

    proc = run("-m", "ctc_gym", "reproduce", "--config", "crane_hoist", "--out", "crane", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert (work / "crane" / "crane_hoist.csv").is_file()

    # the README's "Using the core" snippet, as written, from this folder
    snippet = run("-c", _readme_block("Using the core"))
    assert snippet.returncode == 0, snippet.stderr
    assert snippet.stdout.strip()
