"""TorchRL's collector drives the learning core's learner (dogsheep_marl.training.collector).

The same transitions give the same weights through either driver: a learner fed by
the collector (its TensorDicts through ``store_frames``, its steps through
``CollectorLearning``) and a twin fed the same transitions as the batched env's loop
feeds its members (one ``[1, 7]`` step at a time, ``updates_per_frame`` steps after
each) end with identical weights, targets and Adam moments.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training.collector import store_frames, time_major
from dogsheep_marl.training.learner import UpdateCredit
from dogsheep_marl.training.loop import TrainingRun, one_member_learner
from dogsheep_marl.training.run_base import derive_seed

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
TINY = ["logger=none", "logger.progress_bar=false", "budget.train_episodes=30", "budget.eval_every=0",
        "budget.select_best=false",
        "budget.checkpoint_every=0", "model.learning_starts=40", "model.batch_size=16", "model.hidden=[16,16]",
        "trainer=collector", "collector.frames_per_batch=1"]


def config(primary, run_dir, *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name=primary, overrides=[f"run_dir={run_dir}", *TINY, *extra])


@pytest.mark.parametrize("primary,extra", [
    ("dqn", []), ("dqn", ["model.double_dqn=true", "model.dueling=true"]),
    ("ddpg", ["model.actor_hidden=[16,16]"]), ("ddpg", ["model=td3", "model.actor_hidden=[16,16]", "model.n_step=3"]),
    # PPO: a 16-frame rollout, then 6 epochs of one minibatch (an update is a whole PPO iteration);
    # games of 5 frames, so that time-outs (ended, not terminated) cut its GAE traces
    ("dqn", ["model=ppo", "model.actor_hidden=[16,16]", "model.rollout_steps=16", "model.epochs=6", "env.max_cycles=5"]),
    ("ddpg", ["model=ppo_continuous", "model.actor_hidden=[16,16]", "model.rollout_steps=16", "model.epochs=6", "env.max_cycles=5"]),
])
def test_the_same_transitions_give_the_same_weights_through_either_driver(tmp_path, primary, extra):
    run = TrainingRun(config(primary, tmp_path / "run", *extra))
    seed = run.cfg.seed
    twin = one_member_learner(run.cfg.model, "sheep", run.env, seed)
    twin_generator = torch.Generator().manual_seed(derive_seed(seed, "sample"))
    credit = UpdateCredit(twin.mcfg.updates_per_frame)
    frames = 0
    try:
        for data in run.collector:
            data = time_major(data)
            store_frames(run.learner, data, "sheep")
            run.learning.learn(data.numel())
            for t in range(data.numel()):  # the batched env's loop: one step of one game, then its updates
                f = data[t]
                action = f["sheep", "action"].reshape(1, -1)
                twin.store(f["sheep", "observation"].reshape(1, N_OBS), f["next", "sheep", "observation"].reshape(1, N_OBS),
                           action.squeeze(-1) if twin.algo.discrete else action,
                           f["next", "sheep", "reward"].reshape(1).float(),
                           f["next", "sheep", "terminated"].reshape(1).float(), ended=f["next", "done"].reshape(1))
                if bool(twin.ready()):
                    for _ in range(credit.owed(1)):
                        twin.update(twin_generator)
            frames += data.numel()
            if frames >= 150:
                break
    finally:
        run.collector.shutdown()
    assert run.learner.updates == twin.updates > 50
    for k in twin.nets:
        assert torch.equal(run.learner.nets[k].flat, twin.nets[k].flat), k
        assert torch.equal(run.learner.targets[k].flat, twin.targets[k].flat), k
        assert torch.equal(run.learner.optimisers[k].exp_avg_sq, twin.optimisers[k].exp_avg_sq), k
