"""``model.init_actor=checkpoint:PATH`` (dogsheep_marl.training.init_actor): a DDPG actor that
starts from a saved sheep (an imitation of the oracle, or an RL sheep of another speed ratio),
the seed's other draws unchanged; bad values refused by the key's name; the default path
untouched."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from dogsheep_marl.errors import ConfigError
from dogsheep_marl.params import GameParams
from dogsheep_marl.training import imitation, load_policy, models
from dogsheep_marl.training.checkpoint import save_checkpoint
from dogsheep_marl.training.config import resolve_config
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.population import train_population

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
TINY = ["logger=none", "logger.progress_bar=false", "budget.train_episodes=10", "budget.eval_episodes=200",
        "budget.eval_every=0", "budget.select_best=false", "budget.checkpoint_every=0", "budget.log_every=5",
        "budget.resolution_error=false", "model.learning_starts=50", "model.hidden=[16,16]",
        "model.actor_hidden=[16,16]", "model.batch_size=16"]


def member(run_dir, *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="ddpg", overrides=[f"run_dir={run_dir}", *TINY, *extra])


def saved_sheep(path: Path, hidden=(16, 16), speed_ratio=3.0, seed=7, **network) -> dict:
    """A continuous sheep checkpoint in imitation's format (its own seed's weights; ``network``:
    :func:`imitation.network_architecture`'s ``features`` and ``fourier``)."""
    params = GameParams(sheep_action="continuous", speed_ratio=speed_ratio)
    arch = imitation.network_architecture(params, list(hidden), **network)
    torch.manual_seed(seed)
    net = models.policy_network(arch)
    save_checkpoint(str(path), {"group": "sheep", "model": "imitation_bc", "params": params.as_dict(), "config": {},
                                "policy": {"architecture": arch, "state_dict": net.state_dict()}})
    return net.state_dict()


def learner(cfg, seed=0) -> StackedLearner:
    model = SimpleNamespace(**OmegaConf.to_container(resolve_config(cfg)[0].model))
    return StackedLearner(model, 1, [seed])


def test_the_actor_starts_from_the_checkpoint_and_nothing_else_changes(tmp_path):
    """With ``init_actor`` the actor and its target are the saved sheep's network (of another
    speed ratio: a curriculum's start); the critic, its target and the draws after them are
    those of the run without it (break: loading before the critic's draw, or not copying
    the target, fails it)."""
    weights = saved_sheep(tmp_path / "sheep.pt")
    plain = learner(member(tmp_path / "a", "env.speed_ratio=4.5"))
    warm = learner(member(tmp_path / "b", "env.speed_ratio=4.5", f"model.init_actor=checkpoint:{tmp_path / 'sheep.pt'}"))
    exported = warm.export(0)
    for k, v in weights.items():
        assert torch.equal(exported.state_dict()[k], v), k
    for k, v in warm.targets["actor"].state_dict().items():
        assert torch.equal(v, warm.nets["actor"].state_dict()[k]), k
    for k, v in plain.nets["critic"].state_dict().items():
        assert torch.equal(warm.nets["critic"].state_dict()[k], v), k
    assert not torch.equal(plain.export(0).state_dict()["0.0.weight"], exported.state_dict()["0.0.weight"])


def test_a_fourier_actor_starts_from_an_imitation_of_the_same_shape(tmp_path):
    """A Fourier-fed imitation network (``features=relative``, ``fourier``) starts a learner whose
    actor has the same shape (``model.observation=relative``, ``model.actor_fourier``): its
    Fourier matrix comes with it, and the stacked actor acts as the saved network does (break:
    a ``B`` left at the seed's draw, or the stacked features computed otherwise, fails it); a
    plain learner refuses it by the key."""
    weights = saved_sheep(tmp_path / "fourier.pt", features="relative", fourier=[8, 2.0])
    value = f"model.init_actor=checkpoint:{tmp_path / 'fourier.pt'}"
    warm = learner(member(tmp_path / "f", "model.observation=relative", "model.actor_fourier=[8,2.0]", value))
    exported = warm.export(0)
    for k, v in weights.items():
        assert torch.equal(exported.state_dict()[k], v), k
    obs = torch.rand(32, 7)
    stacked = warm.nets["actor"](warm.policy_input(obs[None]))[0]
    torch.testing.assert_close(stacked, exported(obs))
    with pytest.raises(ConfigError, match=r"model\.init_actor.*the learner's actor is"):
        learner(member(tmp_path / "p", value))


def test_a_warm_started_population_trains_from_the_checkpoints_network(tmp_path):
    """A tiny population with ``init_actor`` trains, grades and writes its checkpoint, and its
    results record the option (break: the population refusing a model key it shares, or the
    option dropped from the resolved config, fails it)."""
    saved_sheep(tmp_path / "sheep.pt", speed_ratio=4.0)
    value = f"checkpoint:{tmp_path / 'sheep.pt'}"
    results = train_population([member(tmp_path / f"m{s}", f"seed={s}", "env.speed_ratio=4.0",
                                       f"model.init_actor={value}") for s in (0, 1)], str(tmp_path / "state"))
    for r in results:
        assert r["config"]["model"]["init_actor"] == value and 0 <= r["grade"]["escape_rate"] <= 1
    assert load_policy(str(tmp_path / "m0" / "checkpoint.pt")).architecture["hidden"] == [16, 16]


@pytest.mark.parametrize("value, why", [
    ("sheep.pt", "checkpoint:PATH"),
    ("checkpoint:", "checkpoint:PATH"),
    ("checkpoint:{tmp}/missing.pt", "no checkpoint file"),
    ("checkpoint:{tmp}/wide.pt", "the learner's actor is"),
])
def test_bad_values_are_refused_naming_the_key(tmp_path, value, why):
    """A value that is no ``checkpoint:PATH``, a missing file, and a network of other widths
    are refused naming ``model.init_actor`` (break: loading a mismatched network by
    broadcasting, or ignoring the option, fails it)."""
    saved_sheep(tmp_path / "wide.pt", hidden=(32, 32))
    cfg = member(tmp_path / "r", f"model.init_actor={value.format(tmp=tmp_path)}")
    with pytest.raises(ConfigError, match=r"model\.init_actor.*" + why):
        train_population([cfg], str(tmp_path / "state"))
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_the_default_is_no_init_actor_and_the_plain_draws(tmp_path):
    """Without the option the resolved config says ``init_actor: null`` and the actor is the
    seed's plain draw (the default path is the run before the option)."""
    cfg = member(tmp_path / "d")
    assert resolve_config(cfg)[0].model.init_actor is None
    built = learner(cfg)
    torch.manual_seed(0)
    plain = models.policy_network(built.architecture)
    for k, v in built.export(0).state_dict().items():
        assert torch.equal(v, plain.state_dict()[k]), k


def test_a_self_play_dog_refuses_a_sheeps_actor(tmp_path):
    """The self-play dog starts from ``selfplay.dog_init``; ``dog_model.init_actor`` (a sheep's
    network) is refused by its name (break: dropping the check lets a sheep's actor start the dog)."""
    from dogsheep_marl.training.selfplay_config import resolve_selfplay_config

    saved_sheep(tmp_path / "sheep.pt")
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(config_name="selfplay", overrides=[f"run_dir={tmp_path / 'sp'}", "dog_model=ddpg", "model=ddpg",
                                                         f"+dog_model.init_actor=checkpoint:{tmp_path / 'sheep.pt'}"])
    with pytest.raises(ConfigError, match=r"dog_model\.init_actor"):
        resolve_selfplay_config(cfg)


def ppo_member(run_dir, *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="ddpg", overrides=[f"run_dir={run_dir}", "model=ppo_continuous", *TINY,
                                                      "model.rollout_steps=32", "model.batch_size=16", *extra])


def test_ppos_mean_starts_from_the_checkpoint_and_its_log_std_is_the_configs(tmp_path):
    """PPO (continuous) with ``init_actor``: its greedy action, ``tanh`` of the mean, is the saved
    network's in every state, its Fourier matrix included, and its log-std is
    ``model.init_log_std`` everywhere; its checkpoint's network is the saved one (break: the
    mean's row left at the seed's draw, the log-std row's weights kept, or the Fourier matrix not
    exported, fails it). A network of another shape is refused by the key."""
    weights = saved_sheep(tmp_path / "fourier.pt", features="relative", fourier=[8, 2.0])
    value = f"model.init_actor=checkpoint:{tmp_path / 'fourier.pt'}"
    warm = learner(ppo_member(tmp_path / "p", "model.observation=relative", "model.actor_fourier=[8,2.0]",
                              "model.init_log_std=-7", "model.log_std_min=-7", value))
    obs = torch.rand(64, 7, generator=torch.Generator().manual_seed(3))
    net = models.policy_network(warm.architecture)
    net.load_state_dict(weights)
    torch.testing.assert_close(warm.greedy(obs[None])[0], net(obs))
    out = warm.nets["actor"](warm.policy_input(obs[None]))[0]
    assert torch.equal(out[:, 1], torch.full((64,), -7.0))
    for k, v in weights.items():
        assert torch.equal(warm.export(0).state_dict()[k], v), k
    with pytest.raises(ConfigError, match=r"model\.init_actor.*the learner's actor is"):
        learner(ppo_member(tmp_path / "q", value))


def test_a_ppo_update_from_a_saturated_start_stays_finite(tmp_path):
    """A started mean far beyond the tanh's edge (μ = 40: the stored action is the edge, its
    ``u`` lost, thousands of σ from the mean) at a log-std of −9: the update's losses and
    weights stay finite (break: reading the ratio unbounded, ``LOG_RATIO_MAX``, overflows it at
    the second step: NaN), and the greedy action stays at the edge."""
    net_path = tmp_path / "sheep.pt"
    saved_sheep(net_path)
    cfg = ppo_member(tmp_path / "s", f"model.init_actor=checkpoint:{net_path}", "model.init_log_std=-9",
                     "model.log_std_min=-9")
    warm = learner(cfg)
    w, b = warm.nets["actor"].layers()[-1]
    with torch.no_grad():
        w[0][:, 0].zero_()
        b[0, 0, 0] = 40.0  # every state's mean: tanh(40) is 1 in float32
    g = torch.Generator().manual_seed(0)
    for _ in range(32):
        obs = torch.rand(1, 7, generator=g)
        action = warm.act(obs, warm.level(torch.zeros(1)), g)
        warm.store(obs, torch.rand(1, 7, generator=g), action, torch.randn(1, generator=g), torch.zeros(1),
                   ended=torch.zeros(1, dtype=torch.bool))
    out = warm.update(g)
    assert all(bool(torch.isfinite(v).all()) for v in out.values())
    assert bool(torch.isfinite(warm.nets["actor"].flat).all())
    assert float((warm.greedy(torch.rand(1, 8, 7)) - 1).abs().max()) <= 1e-6
