"""Systems from outside the package in every tool: ``--import MODULE`` on ``ctc-gym reproduce``
and the baselines' scripts, scenario files of your own, and installed packages' entry points.

The outside system is the cart-pole's declaration under another name, so that what the tools
print for it can be checked against the bundled cart-pole's own results, number for number."""

import json
import textwrap

import gymnasium as gym
import pytest
import yaml

from ctc_gym.models import REGISTRY

MODULE = "outside_cartpole"
SOURCE = """
    import dataclasses

    import ctc_gym
    from ctc_gym.models import get_system

    SYSTEM = dataclasses.replace(get_system("cartpole"), name="outside", stem="OutsideCart", cases=())
    ctc_gym.register_system(SYSTEM)
"""


@pytest.fixture
def outside(tmp_path, monkeypatch):
    """A module on sys.path that registers the system ``outside``; the registries are restored."""
    (tmp_path / f"{MODULE}.py").write_text(textwrap.dedent(SOURCE))
    monkeypatch.syspath_prepend(str(tmp_path))
    systems, ids = dict(REGISTRY), set(gym.registry)
    yield tmp_path
    import sys

    sys.modules.pop(MODULE, None)
    REGISTRY.clear()
    REGISTRY.update(systems)
    for env_id in set(gym.registry) - ids:
        del gym.registry[env_id]


def test_reproduce_runs_an_imported_system_like_the_bundled_one(outside, capsys):
    from importlib.resources import files

    from ctc_gym.cli import main

    case = yaml.safe_load((files("ctc_gym") / "configs" / "paper.yaml").read_text(encoding="utf-8"))
    (outside / "mine.yaml").write_text(yaml.safe_dump({**case, "system": "outside"}))
    argv = ["reproduce", "--config", str(outside / "mine.yaml"), "--no-figures", "--out", str(outside / "a")]
    assert main(argv) == 2
    assert "system must be one of" in capsys.readouterr().err  # not registered without --import
    assert main([*argv, "--import", MODULE]) == 0
    assert main(["reproduce", "--config", "paper", "--no-figures", "--out", str(outside / "b")]) == 0
    (mine,) = json.loads((outside / "a" / "reproduce.json").read_text())["cases"].values()
    (paper,) = json.loads((outside / "b" / "reproduce.json").read_text())["cases"].values()
    assert mine["config"]["system"] == "outside"
    same = [k for k in paper if k not in ("config", "conventions", "wall_time_s")]  # the others: numbers
    assert {k: mine[k] for k in same} == {k: paper[k] for k in same}  # the same numbers, digit for digit


def test_evaluate_takes_an_imported_system_and_a_scenario_file(outside, capsys):
    from baselines.evaluate import main

    (outside / "mine.yaml").write_text("system: outside\n")
    argv = ["--scenarios", f"{outside / 'mine.yaml'},paper", "--policies", "ctc", "--episodes", "1"]
    assert main([*argv, "--out", str(outside / "ev"), "--no-progress"]) == 2
    assert "outside" in capsys.readouterr().err  # an unknown system, named
    assert main([*argv, "--import", MODULE, "--out", str(outside / "ev"), "--no-progress"]) == 0
    rows = {r["scenario"]: r for r in json.loads((outside / "ev" / "results.json").read_text())}
    assert rows["mine"]["system"] == "outside" and (outside / "ev" / "mine.png").is_file()
    assert rows["mine"]["episode_scores"] == rows["paper"]["episode_scores"]  # the same dynamics


def test_bad_imports_and_scenario_files_are_one_line_errors(tmp_path, capsys):
    from baselines.evaluate import main as evaluate
    from ctc_gym.cli import main as cli

    for argv, needle in [
        (["--import", "no_such_module_here"], "no module 'no_such_module_here' on sys.path"),
        (["--import", "not a module"], "--import must name a module"),
        (["--scenarios", str(tmp_path / "missing.yaml")], "cannot read"),
    ]:
        assert evaluate([*argv, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and "\n" not in err and "Traceback" not in err
    (tmp_path / "list.yaml").write_text("- 1\n")
    assert evaluate(["--scenarios", str(tmp_path / "list.yaml"), "--out", str(tmp_path / "x")]) == 2
    assert "must be a mapping" in capsys.readouterr().err
    assert cli(["reproduce", "--import", "no_such_module_here", "--out", str(tmp_path / "r")]) == 2
    assert "no module 'no_such_module_here'" in capsys.readouterr().err


def test_an_installed_entry_point_registers_its_systems_and_a_broken_one_warns(outside, monkeypatch):
    import dataclasses
    import importlib.metadata

    from ctc_gym.plugins import ENTRY_POINT_GROUP, load_entry_points

    cart = REGISTRY["cartpole"]
    good = dataclasses.replace(cart, name="from_package", stem="FromPackage", cases=())

    class EntryPoint:
        def __init__(self, name, obj):
            self.name, self.value, self._obj = name, f"pkg:{name}", obj

        def load(self):
            if isinstance(self._obj, Exception):
                raise self._obj
            return self._obj

    def entry_points(group):
        assert group == ENTRY_POINT_GROUP
        return [EntryPoint("good", lambda: [good]), EntryPoint("broken", ImportError("pkg has no module x"))]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    with pytest.warns(
        RuntimeWarning, match="entry point 'broken' .* not loaded: ImportError: pkg has no module x"
    ):
        ids = load_entry_points()
    assert ids == good.ids() and REGISTRY["from_package"] is good
    env = gym.make("ctc_gym:FromPackageNatCoord-v1")
    assert env.unwrapped.options.system.name == "from_package"
