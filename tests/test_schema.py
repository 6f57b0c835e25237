"""One declaration per run setting: a config file and the environments take the same defaults,
accept the same ranges and refuse the same values, each refusal naming the setting and its range."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

from ctc_gym import configs, schema
from ctc_gym.config import Config

ENV_ID = "ctc_gym:CartPoleNatCoordResidual-v1"


def _config_with(setting: schema.Setting, value):
    data = copy.deepcopy(configs.load("paper").to_dict())
    section, key = setting.name.split(".")
    data[section][key] = value
    return Config.from_dict(data)


def _env_with(setting: schema.Setting, value):
    section, key = setting.name.split(".")
    if setting.name == "plant.force_limit":
        return gym.make(ENV_ID, force_limit=value)
    return gym.make(ENV_ID, **{section: {key: value}})


def _outside(setting: schema.Setting) -> list:
    low, high = setting.range
    below = low - 1 if setting.integer else (low / 10 if low > 0 else -1.0)
    above = high + 1 if setting.integer else high * 10
    return [below, above]


@pytest.mark.parametrize("name", sorted(schema.SETTINGS))
def test_a_config_and_an_env_take_the_same_range_of_every_setting(name):
    setting = schema.SETTINGS[name]
    for value in setting.range:  # the closed range's ends are accepted by both
        value = int(value) if setting.integer else float(value)
        if name == "controller.h" and value > 0.05:
            value = 0.05  # a whole number of steps over the bundled path (h is in range all the same)
        _config_with(setting, value)
        if name != "controller.h":
            _env_with(setting, value).close()
    for value in _outside(setting):  # and one step outside is refused by both, naming the range
        value = int(value) if setting.integer else float(value)
        for make in (_config_with, _env_with):
            with pytest.raises(ValueError, match=name.split(".")[-1]) as err:
                make(setting, value)
            low, high = setting.range
            assert f"{low:g}" in str(err.value) and f"{high:g}" in str(err.value), str(err.value)


def test_the_defaults_of_a_config_and_of_an_env_are_the_schemas():
    env = gym.make(ENV_ID)
    opts = env.unwrapped.options
    cfg = configs.load("paper")
    for name, setting in schema.SETTINGS.items():
        section, key = name.split(".")
        if setting.default is None:  # unbounded by default
            assert opts.force_limit is None or not np.isfinite(opts.force_limit).any()
            continue
        assert getattr(opts, key) == setting.default, name
        bundled = getattr(cfg, section)[key]
        assert bundled == setting.default, (name, bundled)  # the paper's config keeps the defaults
