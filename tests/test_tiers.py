"""The test tiers: the fast one (``pytest -m "not expensive"``) leaves out the Ray sweeps, and bare
``pytest`` imports this checkout's ``baselines`` and ``ctc_gym``."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RAY_SWEEPS = {
    "test_tiny_sweep_on_local_ray",
    "test_trial_that_fails_once_is_retried_from_its_checkpoint",
    "test_interrupted_sweep_resumes_without_rerunning_finished_trials",
    "test_sweep_joins_an_existing_cluster_and_ships_the_project",
}


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _collected(*args: str) -> set[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return {line.split("::")[1].split("[")[0] for line in proc.stdout.splitlines() if "::" in line}


def test_fast_tier_leaves_out_the_ray_sweeps():
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    fast = _collected("-m", "not expensive", "tests/test_sweep.py")
    slow = _collected("-m", "expensive", "tests/test_sweep.py")
    assert RAY_SWEEPS <= slow and not RAY_SWEEPS & fast
    assert "test_shipped_sweep_config_is_valid_with_five_seeds" in fast


@pytest.mark.skipif(sys.version_info < (3, 11), reason="python -P (no script folder on sys.path) is 3.11+")
def test_bare_pytest_imports_this_checkout(tmp_path):
    # `python -P -m pytest` puts no folder of its own on sys.path, as the `pytest` command does.
    probe = tmp_path / "test_probe.py"
    probe.write_text(
        textwrap.dedent(
            f"""
            from pathlib import Path
            import baselines, ctc_gym

            def test_paths():
                root = Path({str(ROOT)!r})
                assert Path(ctc_gym.__file__).resolve().is_relative_to(root)
                assert Path(baselines.__file__).resolve().is_relative_to(root)
            """
        )
    )
    proc = subprocess.run(
        [sys.executable, "-P", "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(ROOT)]
        + ["-c", str(ROOT / "pyproject.toml"), str(probe)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
    )
    assert proc.returncode == 0 and "1 passed" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-2000:]
