"""The private TorchRL and tensordict attributes of dogsheep_marl.compat still exist and mean the same.

Each test fails when an upgrade removes or changes one; the fix then goes in
``dogsheep_marl/compat.py`` alone.
"""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import PettingZooWrapper
from torchrl.record.loggers import get_logger

from dogsheep_marl import compat, dogsheep_v0
from dogsheep_marl.envs.batched import BatchedDogSheepEnv

pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")


def test_the_installed_versions_are_the_tested_ones():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert compat.check_versions() == []


def test_new_tensordict_builds_what_the_public_constructor_builds():
    entries = {"a": torch.zeros(3, 2), "b": torch.ones(3)}
    fast = compat.new_tensordict(dict(entries), torch.Size([3]), torch.device("cpu"))
    assert isinstance(fast, TensorDictBase) and (fast == TensorDict(entries, batch_size=[3])).all()


def test_wrapped_env_is_the_pettingzoo_env_inside_the_wrapper():
    game = dogsheep_v0.parallel_env()
    wrapper = PettingZooWrapper(game, group_map={"dog": ["dog_0"], "sheep": ["sheep_0"]}, categorical_actions=True)
    assert compat.wrapped_env(wrapper) is game


def test_collector_carrier_is_the_observation_the_next_batch_starts_from():
    env = BatchedDogSheepEnv(2, seed=0)
    policy = lambda td: td.update({("sheep", "action"): torch.zeros(2, 1, dtype=torch.int64),  # noqa: E731
                                   ("dog", "action"): torch.zeros(2, 1, 1)})
    collector = Collector(env, policy, frames_per_batch=4, total_frames=-1, track_traj_ids=False,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    carrier = compat.collector_carrier(collector)
    assert isinstance(carrier, TensorDictBase)
    torch.testing.assert_close(carrier["sheep", "observation"], batch["next", "sheep", "observation"][:, -1])
    collector.shutdown()


def test_csv_logger_rows_are_the_logged_scalars(tmp_path):
    logger = get_logger("csv", logger_name=str(tmp_path), experiment_name="logs")
    logger.log_scalar("x", 1.5, step=3)
    rows = compat.csv_logger_rows(logger)
    assert list(rows) == ["x"] and [tuple(map(float, r)) for r in rows["x"]] == [(3.0, 1.5)]
