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
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ctc_gym.reproduce as rep
from ctc_gym import cli, configs
from ctc_gym._io import TEMP_DIR, atomic_write_text
from ctc_gym.config import MAX_STEPS, Config, load_yaml_text
from ctc_gym.reproduce import format_table, reproduce, simulate

ROOT = Path(__file__).resolve().parents[1]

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
            "paper",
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
    assert sorted(p.name for p in out.iterdir()) == ["reproduce.json", "unbounded.csv", "unbounded.png"]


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


# ---------------------------------------------------------------------------- bad input, one line
BILLION_LAUGHS = "\n".join(
    ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    + [f"{chr(98 + i)}: &{chr(98 + i)} [{','.join(['*' + chr(97 + i)] * 9)}]" for i in range(8)]
    + ["name: *i"]
)


def _run_cli(capsys, args):
    """``ctc-gym`` in process: (exit code, stdout, stderr); an escaping exception fails the test."""
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _assert_one_line_error(code, err, *needles):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ctc-gym: error: "), err
    assert len(lines[0]) <= 500, len(lines[0])
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _id(value):
    return value[:24].replace("\n", " ") if isinstance(value, str) else "-".join(value)[:24]


@pytest.mark.parametrize(
    "text, needles",
    [
        ("controller: {h: [0.01\n", ["invalid YAML", "line"]),
        ("!!python/object:os.system {}\n", ["invalid YAML", "python/object"]),
        ("model: !!python/name:os.system\n", ["invalid YAML", "python/name"]),
        ("x: " + "[" * 5000 + "]" * 5000 + "\n", ["nesting deeper"]),
        ("self: &s [*s]\n", ["recursive alias"]),
        (BILLION_LAUGHS, ["aliases", "10000"]),
        ("system: []\n", ["system must be one of"]),
        ("system: {a: 1}\n", ["system must be one of"]),
        (f"name: {'x' * 300}\n", ["name must be 1 to 64 characters"]),
        ("name: ../evil\n", ["name must be"]),
        ("name: .hidden\n", ["name must be"]),
        ("trajectory: []\n", ["trajectory must be a mapping"]),
        ("trajectory: 0\n", ["trajectory must be a mapping"]),
        ("trajectory: false\n", ["trajectory must be a mapping"]),
        ("{1: 2, a: 3}\n", ["keys must be strings"]),
        ("controller: {h: 10}\n", ["controller.h", "[0.0001, 0.1]"]),
        ("controller: {h: 1.0e-7}\n", ["controller.h", "[0.0001, 0.1]"]),
        (f"controller: {{h: {10**400}}}\n", ["controller.h"]),
        ("controller: {max_iterations: 1000000000}\n", ["controller.max_iterations", "[1, 1000]"]),
        ("controller: {tol_step: 1.0}\n", ["controller.tol_step", "[1e-15, 0.001]"]),
        ("controller: {Kp: [1.0e+300, 1, 1]}\n", ["controller.Kp", "[-1e+06, 1e+06]"]),
        ("plant: {substeps: 100000000}\n", ["plant.substeps", "[1, 1000]"]),
        ("plant: {alpha: 1.0e+9}\n", ["plant.alpha", "[0, 1000]"]),
        ("plant: {force_limit: 1.0e+300}\n", ["plant.force_limit", "10000"]),
        ("model: {m1: 1.0e+30}\n", ["model.m1", "[0.001, 10000]"]),
        ("model: {L: 1.0e+30}\n", ["model.L"]),
        ("trajectory: {duration: 1.0e+300}\n", ["trajectory.duration", "[0.001, 100000]"]),
        ("trajectory: {duration: 5000.0}\n", ["trajectory.duration / controller.h", str(MAX_STEPS)]),
        ("trajectory: {x0: 1.0e+200}\n", ["trajectory.x0", "[-1000, 1000]"]),
        ("trajectory: {moves: [{steepness: 1.0e+9}]}\n", ["trajectory.moves[0].steepness"]),
        ("trajectory: {moves: [" + ", ".join(["{}"] * 101) + "]}\n", ["trajectory.moves", "at most 100"]),
        ("Kp: " + "[" + ", ".join(["1"] * 30000) + "]\n", ["larger than"]),
        ("Kp: " + "[" + ", ".join(["1"] * 15000) + "]\n", ["more than 10000 values"]),
    ],
    ids=_id,
)
def test_cli_refuses_bad_config_with_one_line(tmp_path, capsys, text, needles):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    t0 = time.perf_counter()
    code, out, err = _run_cli(capsys, ["reproduce", "--config", str(bad), "--out", str(tmp_path / "o")])
    assert time.perf_counter() - t0 < 10
    _assert_one_line_error(code, err, *needles)
    assert not list((tmp_path / "o").glob("*"))


_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 2, 0.01, 15.0, -1.5, 1e-9, 1e300]),
    st.text(max_size=8),
)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _section(keys):
    return st.dictionaries(st.one_of(st.sampled_from(keys), st.text(max_size=4)), _VALUES, max_size=4)


_CONFIGS = st.fixed_dictionaries(
    {},
    optional={
        "name": st.one_of(st.text(max_size=80), _VALUES),
        "system": st.one_of(st.sampled_from(["cartpole", "crane_hoist"]), _VALUES),
        "model": st.one_of(_section(["m1", "m2", "L", "g", "m_w", "viscous", "coulomb"]), _VALUES),
        "controller": st.one_of(_section(["Kp", "Kd", "h", "tol_step", "max_iterations"]), _VALUES),
        "plant": st.one_of(_section(["alpha", "beta", "force_limit", "substeps"]), _VALUES),
        "trajectory": st.one_of(_section(["x0", "duration", "moves", "x2", "z2"]), _VALUES),
    },
)


@settings(max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(_CONFIGS)
def test_any_config_data_builds_or_raises_one_line_value_error(data):
    try:
        cfg = Config.from_dict(data)
    except ValueError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and len(msg) <= 400, msg
    else:
        assert Config.from_dict(cfg.to_dict()).to_dict() == cfg.to_dict()


@settings(max_examples=300, deadline=None, database=None)
@given(st.text(max_size=200))
def test_any_yaml_text_parses_or_raises_one_line_value_error(text):
    try:
        load_yaml_text(text, "t.yaml")
    except ValueError as exc:
        assert str(exc).startswith("t.yaml: ") and "\n" not in str(exc) and len(str(exc)) <= 400


def test_cli_refuses_non_utf8_and_missing_files(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"name: \xff\xfe\n")
    code, _, err = _run_cli(capsys, ["reproduce", "--config", str(bad), "--out", str(tmp_path / "o")])
    _assert_one_line_error(code, err, "UTF-8")
    code, _, err = _run_cli(capsys, ["reproduce", "--config", "paper_saturatd", "--out", str(tmp_path / "o")])
    _assert_one_line_error(code, err, "paper_saturatd", "paper_saturated")
    code, _, err = _run_cli(capsys, ["reproduce", "--config", str(tmp_path), "--out", str(tmp_path / "o")])
    _assert_one_line_error(code, err, "not a file")
    spaced = tmp_path / "my case.yaml"
    spaced.write_text("controller: {h: 0.01}\n")
    code, _, err = _run_cli(capsys, ["reproduce", "--config", str(spaced), "--out", str(tmp_path / "o")])
    _assert_one_line_error(code, err, "set name:")


def test_crane_without_controller_section_uses_its_own_gains():
    cfg = Config.from_dict({"system": "crane_hoist"})
    assert np.asarray(cfg.controller["Kp"]).tolist() == [8.0, 0.8, 0.8, 8.0]
    assert np.asarray(cfg.controller["Kd"]).tolist() == [20.0, 4.0, 4.0, 20.0]
    assert Config(system="crane_hoist").controller["Kp"] == [8.0, 0.8, 0.8, 8.0]
    assert Config.from_dict({}).controller["Kp"] == [8.0, 0.8, 0.8]  # the cart-pole's, the paper's
    partial = Config.from_dict({"system": "crane_hoist", "controller": {"h": 0.005}})
    assert partial.controller["Kd"] == [20.0, 4.0, 4.0, 20.0] and partial.h == 0.005


def test_null_sections_mean_the_defaults():
    cfg = Config.from_dict({"trajectory": None, "controller": None, "plant": None})
    assert cfg.to_dict() == Config().to_dict()


def _out_cases(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = [
        ("", "empty path"),
        (str(a_file), "is a file"),
        (str(a_file / "sub" / "dir"), "which is a file"),
    ]
    if os.geteuid() == 0:  # root writes into any chmod-ed folder: use a kernel folder instead
        cases.append(("/sys/kernel", "not a writable folder"))
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        cases.append((str(ro), "not a writable folder"))
        cases.append((str(ro / "sub"), "not a writable folder"))
    return cases


def test_cli_checks_out_before_simulating(tmp_path, capsys, monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("simulated although --out is unusable")

    monkeypatch.setattr(rep, "simulate", boom)
    for out, needle in _out_cases(tmp_path):
        code, _, err = _run_cli(capsys, ["reproduce", "--config", "paper", "--no-figures", "--out", out])
        _assert_one_line_error(code, err, "--out", needle)
    assert (tmp_path / "a_file").read_text() == "x"
    with pytest.raises(ValueError, match="is a file"):
        reproduce([configs.load("paper")], tmp_path / "a_file", figures=False)


def test_cli_bad_input_prints_no_traceback(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(BILLION_LAUGHS)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for args in (["--config", str(bomb), "--out", str(tmp_path / "o")], ["--out", ""]):
        proc = subprocess.run(
            [sys.executable, "-m", "ctc_gym", "reproduce", *args],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
            env=env,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("ctc-gym: error: ") and proc.stderr.count("\n") == 1, proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr) < 500
    assert list(tmp_path.iterdir()) == [bomb]  # --out "" wrote nothing into the working directory


# ---------------------------------------------------------------------------- writes
def _short_case(name: str) -> Config:
    data = configs.load("paper").to_dict()
    data["name"] = name
    data["trajectory"]["duration"] = 1.0
    return Config.from_dict(data)


def test_multi_config_reproduce_is_all_or_nothing(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    old = {"first.csv": "old first\n", "reproduce.json": '{"old": true}\n'}
    for name, text in old.items():
        (out / name).write_text(text)
    real = rep.simulate
    calls = []

    def fail_second(cfg, **kwargs):
        calls.append(cfg.name)
        if len(calls) == 2:
            raise ValueError("second case failed")
        return real(cfg, **kwargs)

    monkeypatch.setattr(rep, "simulate", fail_second)
    with pytest.raises(ValueError, match="second case failed"):
        reproduce([_short_case("first"), _short_case("second")], out, figures=False)
    assert calls == ["first", "second"]
    assert sorted(p.name for p in out.iterdir()) == sorted(old)
    for name, text in old.items():
        assert (out / name).read_text() == text
    monkeypatch.setattr(rep, "simulate", real)
    reproduce([_short_case("first"), _short_case("second")], out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == ["first.csv", "reproduce.json", "second.csv"]
    assert set(json.loads((out / "reproduce.json").read_text())["cases"]) == {"first", "second"}


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_killed_write_leaves_no_output_lookalike_and_is_cleaned_up(tmp_path):
    out = tmp_path / "out"
    child = (
        "import os, signal, sys\n"
        "from ctc_gym._io import atomic_path\n"
        "with atomic_path(sys.argv[1]) as tmp:\n"
        "    open(tmp, 'w').write('half a csv')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", child, str(out / "unbounded.csv")], env=env, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert [p.name for p in out.iterdir()] == [TEMP_DIR]  # nothing that looks like an output
    assert list(out.glob("*.csv")) == [] and list(out.glob("*unbounded*")) == []
    assert len(list((out / TEMP_DIR).iterdir())) == 1
    # a leftover of an older version, beside the outputs
    legacy = out / ".unbounded.csv.k2j4_x9q.csv"
    legacy.write_text("half a csv")
    keep = out / ".unbounded.csv.notes"  # not a temporary file of ours
    keep.write_text("mine")
    reproduce([_short_case("unbounded")], out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == sorted([keep.name, "reproduce.json", "unbounded.csv"])


def test_temp_files_of_running_writers_are_kept(tmp_path):
    tmp_dir = tmp_path / TEMP_DIR
    tmp_dir.mkdir()
    mine = tmp_dir / f"a.csv.pid{os.getpid()}.abcdefgh.csv"
    mine.write_text("in progress")
    dead = tmp_dir / f"b.csv.pid{_dead_pid()}.abcdefgh.csv"
    dead.write_text("killed")
    atomic_write_text(tmp_path / "c.txt", "done\n")
    assert mine.exists() and not dead.exists()
    assert (tmp_path / "c.txt").read_text() == "done\n"


# ---------------------------------------------------------------------------- the table
def test_format_table_labels_every_number(unbounded_run, saturated_run):
    table = format_table([unbounded_run, saturated_run])
    header, rule, *rows = table.splitlines()
    columns = [c for c in header.strip().split("  ") if c.strip()]
    assert "max|x1d-x1an| mm" in columns and "max|z2d-z2an| mm" in columns
    assert "max|x2-x2d| mm" in columns and "max|F-Fan| N" in columns
    for row in rows:
        cells = row.split()
        assert len(cells) == len(columns), (columns, cells)
    m = unbounded_run.metrics
    col = columns.index("max|z2d-z2an| mm")
    assert float(rows[0].split()[col]) == pytest.approx(m["max_abs_z2d_minus_z2an_m"] * 1e3, abs=1e-3)
