"""Shared fixtures: the paper's model, trajectory and closed-loop runs (computed once)."""

from __future__ import annotations

import numpy as np
import pytest

from ctc_gym import configs
from ctc_gym.config import Config
from ctc_gym.models import CartPoleModel
from ctc_gym.reproduce import simulate
from ctc_gym.trajectory import ArctanTrajectory


@pytest.fixture(scope="session")
def model() -> CartPoleModel:
    return CartPoleModel()


@pytest.fixture(scope="session")
def trajectory() -> ArctanTrajectory:
    return ArctanTrajectory()


@pytest.fixture(scope="session")
def paper_config() -> Config:
    return configs.load("paper")


@pytest.fixture(scope="session")
def saturated_config() -> Config:
    return configs.load("paper_saturated")


@pytest.fixture(scope="session")
def unbounded_run(paper_config):
    return simulate(paper_config)


@pytest.fixture(scope="session")
def saturated_run(saturated_config):
    return simulate(saturated_config)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
