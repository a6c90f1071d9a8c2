"""Any learner on either side of self-play: a pair is the sheep's config (``model=``) and the
dog's (``dog_model=``), and the one loop runs each; a pair the rules cannot play is refused
naming the key and what is allowed. Tiny runs: they show each pair trains, writes policies
of its own action sets and is graded from the rules, not how well it learns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl.errors import ConfigError
from dogsheep_marl.training.checkpoint import load_policy
from dogsheep_marl.training.selfplay import SelfPlayPopulation
from dogsheep_marl.training.selfplay_config import resolve_selfplay_config
from dogsheep_marl.training.selfplay_exploitability import DP_TOLERANCE_POINTS

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
# tests/test_selfplay.py's game with a dog four times the default speed (short episodes, a DP of
# few layers); one periodic grading at the end, and a final grade on 200 starts without the
# fine-resolution solve (what these tests check is the periodic row).
TINY = ["logger=none", "logger.progress_bar=false", "env.speed_ratio=5", "env.dog_speed=64",
        "model.hidden=[16,16]", "dog_model.hidden=[16,16]", "model.learning_starts=40", "dog_model.learning_starts=40",
        "budget.train_episodes=16", "budget.eval_every=16", "budget.periodic_eval_episodes=20",
        "budget.eval_episodes=200", "budget.resolution_error=false", "budget.checkpoint_every=0", "selfplay.pool_every=4", "selfplay.opponent_every=2", "selfplay.pool_probability=0.5",
        "selfplay.sheep_selection=last", "selfplay.dog_selection=last", "model.updates_per_frame=0.25", "dog_model.updates_per_frame=0.25"]
ACTORS = ["model.actor_hidden=[16,16]"]
DOG_ACTOR = ["dog_model.actor_hidden=[16,16]"]
PAIRS = {  # name: (overrides, the sheep's action set, the dog's)
    "continuous (DDPG sheep, DDPG dog)": (["model=ddpg", "dog_model=ddpg", *ACTORS, *DOG_ACTOR], "continuous", "continuous"),
    "continuous (SAC sheep, DDPG dog)": (["model=sac", "dog_model=ddpg", *ACTORS, *DOG_ACTOR], "continuous", "continuous"),
    "DQN pair": (["model=dqn", "dog_model=dqn"], "attenuated", "discrete"),
    "mixed (DDPG sheep, DQN dog)": (["model=ddpg", "dog_model=dqn", *ACTORS], "continuous", "discrete"),
    "fixed ±π/4 (DQN-A sheep, DDPG dog)": (["model=dqn_a", "dog_model=ddpg", *DOG_ACTOR], "fixed", "continuous"),
}


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="selfplay", overrides=list(overrides))


@pytest.mark.parametrize("pair", list(PAIRS))
def test_every_pair_trains_on_the_one_loop_and_is_graded_from_the_rules(pair, tmp_path):
    overrides, sheep_action, dog_action = PAIRS[pair]
    pop = SelfPlayPopulation([config(f"run_dir={tmp_path}", *TINY, *overrides)])
    assert (pop.params[0].sheep_action, pop.params[0].dog_action) == (sheep_action, dog_action)
    pop.train()
    assert all(pop.updates[side][0] > 0 for side in ("dog", "sheep")), pop.updates
    obs = np.random.default_rng(0).random((64, 7)).astype(np.float32)
    for side, action_set in (("dog", dog_action), ("sheep", sheep_action)):
        policy = load_policy(str(tmp_path / f"{side}.pt"))
        assert policy.params == pop.params[0]
        actions = np.asarray(policy(obs))
        if action_set == "continuous":  # an arc fraction or a deflection in [-1, 1]
            assert actions.dtype == np.float32 and np.all(np.abs(actions) <= 1)
        else:
            assert np.issubdtype(actions.dtype, np.integer)
            assert set(actions.ravel()) <= set(range(3 if side == "dog" else 2))
    (row,) = pop.progress[0].history["eval"]  # the grading at the end: both sides from the rules
    assert row["frames"] == pop.progress[0].frames
    assert row["dog_exploitability"] >= -DP_TOLERANCE_POINTS  # the dog reads (rs, Δθ): its best response is exact
    assert row["sheep_exploitability_ci"][1] >= -DP_TOLERANCE_POINTS
    assert row["nash_conv"] == pytest.approx(row["dog_exploitability"] + row["sheep_exploitability"])


@pytest.mark.parametrize(
    ("overrides", "key", "allowed"),
    [
        (["dog_model.algorithm=sac"], "dog_model.algorithm", "['dqn', 'ddpg']"),
        (["dog_model.algorithm=ppo"], "dog_model.algorithm", "['dqn', 'ddpg']"),
        (["dog_model=ddpg", "env.dog_action=discrete"], "env.dog_action", "needs 'continuous'"),
        (["dog_model=dqn", "env.dog_action=continuous"], "env.dog_action", "needs 'discrete'"),
        (["model=sac", "env.sheep_action=attenuated"], "env.sheep_action", "needs one of ['continuous']"),
        (["model=ppo", "env.sheep_action=continuous"], "env.sheep_action", "needs one of ['attenuated', 'fixed', 'discrete']"),
        (["model=dqn", "env.sheep_action=continuous"], "env.sheep_action", "uses sheep_action='attenuated'"),
        (["model=ddpg", "dog_model=ddpg", "model.n_step=3"], "model.n_step", "n_step=1"),
    ],
)
def test_a_pair_the_rules_cannot_play_is_refused_naming_the_key_and_what_is_allowed(overrides, key, allowed):
    with pytest.raises(ConfigError) as err:
        resolve_selfplay_config(config(*overrides))
    assert f"invalid config {key}=" in str(err.value) and allowed in str(err.value), str(err.value)
