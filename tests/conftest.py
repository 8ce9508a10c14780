from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from torchrl_nrt import RewardMachine

DATA = Path(__file__).parent / "data"


def load(name: str, **kwargs) -> RewardMachine:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine.from_file(DATA / name, **kwargs)


@pytest.fixture
def nchain_rm() -> RewardMachine:
    return load("nchain_a22.rm")


@pytest.fixture
def cheetah_rm() -> RewardMachine:
    return load("halfcheetah_a3.rm")


@pytest.fixture
def office_rm() -> RewardMachine:
    return load("office_toro.rm")
