import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from ctc_gym.config import Config
from ctc_gym.reproduce import CONFIG_DIR, simulate

REQUIRED_COLUMNS = "t,x2d,x1an,z2an,psian,Fan,lambdaan,x1d,z2d,lambdad,F_cmd,F_applied,x1,x2,z2,psi"
REQUIRED_KEYS = (
    "max_abs_x2_error_m",
    "rms_x2_error_m",
    "max_abs_x1d_minus_x1an_m",
    "max_abs_F_minus_Fan_N",
    "newton_iterations_mean",
    "newton_iterations_max",
    "max_constraint_residual_m",
    "wall_time_s",
)


def test_paper_fig3_unbounded(unbounded_run):
    m = unbounded_run.metrics
    assert m["max_abs_x2_error_m"] <= 1.2e-3
    assert m["max_abs_x1d_minus_x1an_m"] <= 0.6e-3
    assert m["max_abs_F_minus_Fan_N"] <= 0.03
    assert m["newton_iterations_max"] <= 6 and m["newton_nonconverged_steps"] == 0
    assert m["newton_svd_steps"] == 0
    assert m["max_constraint_residual_m"] <= 1e-9
    assert m["reference_residual"] <= 1e-6


def test_paper_fig4_saturated(saturated_run):
    m = saturated_run.metrics
    assert 0.090 <= m["max_abs_x2_error_m"] <= 0.110
    assert m["final_abs_x2_error_m"] <= 5e-3  # recovers (docs/paper_notes.md: 3.5 mm by t = 15 s)
    assert np.max(np.abs(saturated_run.columns["F_applied"])) <= 0.3554 + 1e-15
    assert m["saturated_fraction"] > 0


def test_errors_shrink_linearly_with_h(paper_config):
    errs = {}
    for h in (0.01, 0.005):
        data = paper_config.to_dict()
        data["controller"]["h"] = h
        errs[h] = simulate(Config.from_dict(data)).metrics
    for key in ("max_abs_x2_error_m", "max_abs_x1d_minus_x1an_m", "max_abs_F_minus_Fan_N"):
        ratio = errs[0.01][key] / errs[0.005][key]
        assert 1.7 <= ratio <= 2.3, (key, ratio)


def test_cli_writes_json_csv_png(tmp_path):
    out = tmp_path / "rep"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ctc_gym",
            "reproduce",
            "--config",
            str(CONFIG_DIR / "paper.yaml"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "unbounded" in proc.stdout
    payload = json.loads((out / "reproduce.json").read_text())
    case = payload["cases"]["unbounded"]
    for key in REQUIRED_KEYS:
        assert key in case
    assert case["config"]["plant"]["force_limit"] is None
    header = (out / "unbounded.csv").read_text().splitlines()[0].split(",")
    assert set(REQUIRED_COLUMNS.split(",")) <= set(header)
    rows = np.loadtxt(out / "unbounded.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == 1501
    assert (out / "unbounded.png").stat().st_size > 20_000


def test_cli_reports_bad_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"model": {"m1": -1.0}}))
    proc = subprocess.run(
        [sys.executable, "-m", "ctc_gym", "reproduce", "--config", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "model.m1" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "data, field",
    [
        ({"model": {"m1": 0}}, "model.m1"),
        ({"model": {"mass": 1}}, "mass"),
        ({"controller": {"h": -0.01}}, "controller.h"),
        ({"controller": {"Kp": [1, 2]}}, "controller.Kp"),
        ({"plant": {"force_limit": -0.3}}, "plant.force_limit"),
        ({"plant": {"gamma": 1}}, "gamma"),
        ({"colour": "red"}, "colour"),
        ({"system": "submarine"}, "system"),
        ({"trajectory": {"duration": 15.005}}, "multiple of"),
    ],
)
def test_bad_config_raises_naming_field(data, field):
    with pytest.raises(ValueError, match=field):
        Config.from_dict(data)


def test_config_round_trip(paper_config):
    again = Config.from_dict(paper_config.to_dict())
    assert again.to_dict() == paper_config.to_dict()
    assert paper_config.to_dict()["controller"]["Kp"] == [8.0, 0.8, 0.8]
    assert paper_config.to_dict()["plant"]["force_limit"] is None
