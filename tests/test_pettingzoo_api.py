"""PettingZoo's own conformance tests, for every configuration of the game that
changes a space or the start: each sheep action set × each dog action set × each
spawn (spec, *Actions* and *Start of an episode*)."""

from __future__ import annotations

import itertools
import math
from functools import partial
from types import SimpleNamespace

import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, seed_test

from dogsheep_marl import dogsheep_v0
from dogsheep_marl.params import DOG_ACTION_SETS, SHEEP_ACTION_SETS, SHEEP_SPAWNS

CONFIGS = [
    {"sheep_action": sheep, "dog_action": dog, "sheep_spawn": spawn}
    for sheep, dog, spawn in itertools.product(SHEEP_ACTION_SETS, DOG_ACTION_SETS, SHEEP_SPAWNS)
]
IDS = ["-".join(c.values()) for c in CONFIGS]
NUM_CYCLES = 200

# PettingZoo's tests report many of their findings only as warnings.
pytestmark = pytest.mark.filterwarnings("error::UserWarning")

# The sheep at the centre, the dog opposite on the rim.
FAR_START = {"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": math.pi}

configs = pytest.mark.parametrize("config", CONFIGS, ids=IDS)


@configs
def test_parallel_api(config):
    parallel_api_test(dogsheep_v0.parallel_env(**config), num_cycles=NUM_CYCLES)


@configs
def test_aec_api(config):
    api_test(dogsheep_v0.env(**config), num_cycles=NUM_CYCLES)


@configs
def test_aec_seed(config):
    seed_test(partial(dogsheep_v0.env, **config), num_cycles=NUM_CYCLES)


@configs
def test_parallel_seed(config):
    parallel_seed_test(partial(dogsheep_v0.parallel_env, **config), num_cycles=NUM_CYCLES)


@configs
def test_max_cycles(config):
    """``max_cycles_test`` resets without a seed and requires the episode to last
    exactly ``max_cycles=4`` steps, but about 12% of random starts end (capture
    or escape) within 4 steps. So the env is built with the ``start=`` option
    fixing the sheep at the centre and the dog on the far side: in 4 steps the
    sheep runs at most ``4·vs = 32 < R − c = 180``, so it can neither reach the
    rim nor come within the capture distance, and only truncation can end it."""
    start = dict(FAR_START)
    game = SimpleNamespace(
        parallel_env=partial(dogsheep_v0.parallel_env, start=start, **config),
        env=partial(dogsheep_v0.env, start=start, **config),
    )
    max_cycles_test(game)


@configs
def test_render(config, monkeypatch):
    """Both render modes, headless: SDL's dummy video driver stands in for a
    display, so ``human`` opens its pygame window nowhere."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    render_test(partial(dogsheep_v0.env, **config))
