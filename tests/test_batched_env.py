"""The batched TorchRL env against the PettingZoo env and TorchRL's conventions.

The differential tests play the same 1,000 games per configuration in both
envs — the same starts through ``reset(options=...)``, the same actions (the
named policies' on half the games, uniformly random ones drawn up front from a
seeded NumPy generator on the other half) — and ask for identical outcomes,
lengths, birth regions and (float32) rewards, and positions within 1e-6. The batched env plays all the
games of a configuration in one batch, holding the finished ones with the
``"_step"`` mask; the PettingZoo env plays them one after another.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, PettingZooWrapper
from torchrl.envs.utils import check_env_specs

from dogsheep_marl import GameParams, Outcome, dogsheep_v0
from dogsheep_marl.envs.batched import GROUP_MAP, BatchedDogSheepEnv, action_sizes
from dogsheep_marl.ops import NUMPY, torch_ops
from dogsheep_marl.policies import make_policy
from dogsheep_marl.rules import wrap

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")

DOG, SHEEP = GROUP_MAP["dog"][0], GROUP_MAP["sheep"][0]
EPISODES = 1000
CAPTURED, ESCAPED, TRUNCATED = (int(o) for o in (Outcome.CAPTURED, Outcome.ESCAPED, Outcome.TRUNCATED))
TIMEOUT = "eq. 20 time-out rewards"

# Every sheep action set with both dog action sets, each with other values of
# the other parameters, and what its 1,000 games must reach: the outcomes, and
# time-out rewards (where the games last long enough for eq. 20 to bite).
CONFIGS = {
    "attenuated-continuous": ({}, {CAPTURED, ESCAPED, TIMEOUT}),
    "attenuated-discrete": (
        dict(dog_action="discrete", speed_ratio=3.0, timeout_scale=0.2, sheep_spawn="uniform_area", max_cycles=30),
        {CAPTURED, ESCAPED, TRUNCATED, TIMEOUT},
    ),
    "fixed-continuous": (
        dict(sheep_action="fixed", fixed_deflection=0.3, max_cycles=12, radius=150.0),
        {CAPTURED, ESCAPED, TRUNCATED},
    ),
    "fixed-discrete": (
        dict(sheep_action="fixed", dog_action="discrete", fixed_deflection=math.pi / 2, timeout_reward=False,
             speed_ratio=0.8),
        {CAPTURED, ESCAPED},
    ),
    "discrete-continuous": (
        dict(sheep_action="discrete", n_deflections=7, dog_size=5.0, sheep_size=2.0, max_cycles=150),
        {CAPTURED, ESCAPED, TRUNCATED, TIMEOUT},
    ),
    "discrete-discrete": (
        dict(sheep_action="discrete", dog_action="discrete", max_cycles=100),
        {CAPTURED, ESCAPED, TRUNCATED, TIMEOUT},
    ),
    "continuous-continuous": (
        dict(sheep_action="continuous", dog_speed=20.0, radius=250.0, speed_ratio=4.0),
        {CAPTURED, ESCAPED, TIMEOUT},
    ),
    "continuous-discrete": (
        dict(sheep_action="continuous", dog_action="discrete", max_cycles=80, timeout_scale=0.5),
        {CAPTURED, ESCAPED, TRUNCATED, TIMEOUT},
    ),
}


def starts(p: GameParams, n: int, rng: np.random.Generator):
    """``n`` starts: mostly uniform, with sheep at the centre, near the rim and
    within the capture distance of the dog mixed in."""
    rs = rng.uniform(0.0, p.radius, n)
    theta_s = rng.uniform(-math.pi, math.pi, n)
    theta_d = rng.uniform(-math.pi, math.pi, n)
    rs[::37] = 0.0
    rs[5::41] = p.radius - rng.uniform(0.0, p.sheep_speed, rs[5::41].size)
    theta_d[9::43] = theta_s[9::43] + rng.uniform(-0.02, 0.02, theta_s[9::43].size)
    rs[9::43] = p.radius - p.capture_distance / 2
    return rs, theta_s, theta_d


def random_actions(n_actions, steps: int, n: int, rng: np.random.Generator):
    """A ``[steps, n]`` table of uniformly random actions of a set (``None``: continuous)."""
    if n_actions is None:
        return rng.uniform(-1.0, 1.0, (steps, n)).astype(np.float32)
    return rng.integers(0, n_actions, (steps, n))


def sheep_policies(p: GameParams):
    if p.sheep_action in ("attenuated", "fixed"):  # these sets cannot run straight
        names = ["tangent", "random"]
    else:
        names = ["straight", "kinematic", "tangent", "random"]
    return [make_policy(name, p, **({"seed": 7} if name == "random" else {})) for name in names]


def as_action(values, n_actions):
    """A ``[N]`` batch of actions in the layout of the env's action spec."""
    if n_actions is None:
        return torch.as_tensor(values, dtype=torch.float32).reshape(-1, 1, 1)
    return torch.as_tensor(values, dtype=torch.int64).reshape(-1, 1)


def play_batched(p: GameParams, start, tables):
    """Plays every game in one batch; returns the actions it took and, per step
    and game, the rewards, positions and outcomes (``[steps, N]``)."""
    n = start[0].size
    env = BatchedDogSheepEnv(n, seed=0, **p.as_dict())
    sizes = action_sizes(p)
    dog_policy = make_policy("scripted", p)
    sheep = sheep_policies(p)
    scripted = np.arange(n) < n // 2  # these games follow the named policies
    which_sheep = np.arange(n) % len(sheep)
    td = env.reset(options=dict(zip(("sheep_r", "sheep_theta", "dog_theta"), start)))
    birth = td["sheep", "info", "birth_region"].reshape(n).numpy().copy()
    running = torch.ones(n, 1, dtype=torch.bool)
    record = {k: [] for k in ("dog", "sheep", "sheep_reward", "dog_reward", "rs", "theta_s", "theta_d", "outcome")}
    for step in range(p.max_cycles):
        obs = td["sheep", "observation"][:, 0]
        dog = np.where(scripted, dog_policy(obs).reshape(n).numpy(), tables["dog"][step])
        sheep_action = tables["sheep"][step].copy()
        for k, policy in enumerate(sheep):
            chosen = scripted & (which_sheep == k)
            sheep_action[chosen] = policy(obs).reshape(n).numpy()[chosen]
        td["dog", "action"] = as_action(dog, sizes["dog"])
        td["sheep", "action"] = as_action(sheep_action, sizes["sheep"])
        td["_step"] = running.clone()
        td = env.step(td)
        nxt = td["next"]
        for key, value in (("dog", dog), ("sheep", sheep_action),
                           ("sheep_reward", nxt["sheep", "reward"].reshape(n).numpy()),
                           ("dog_reward", nxt["dog", "reward"].reshape(n).numpy()),
                           ("rs", env.rs.numpy()), ("theta_s", env.theta_s.numpy()), ("theta_d", env.theta_d.numpy()),
                           ("outcome", nxt["sheep", "info", "outcome"].reshape(n).numpy())):
            record[key].append(np.array(value, copy=True))
        running &= ~nxt["done"]
        if not running.any():
            break
        td = env.step_mdp(td)
    return {k: np.stack(v) for k, v in record.items()}, birth


def play_pettingzoo(p: GameParams, start, actions):
    """Plays the games one by one with the given ``[steps, N]`` actions; returns
    per game the lists of sheep rewards, positions, the outcome and birth region."""
    env = dogsheep_v0.parallel_env(**p.as_dict())
    dog_kind = float if p.dog_action == "continuous" else int
    sheep_kind = float if p.sheep_action == "continuous" else int
    games = []
    for i in range(start[0].size):
        env.reset(options={"sheep_r": float(start[0][i]), "sheep_theta": float(start[1][i]),
                           "dog_theta": float(start[2][i])})
        rewards, positions = [], []
        for dog, sheep in zip(actions["dog"][:, i].tolist(), actions["sheep"][:, i].tolist()):
            _, reward, _, _, info = env.step({DOG: dog_kind(dog), SHEEP: sheep_kind(sheep)})
            rewards.append(reward[SHEEP])
            positions.append((env.rs, env.theta_s, env.theta_d))
            if not env.agents:
                break
        games.append((rewards, positions, info[SHEEP]["outcome"], info[SHEEP]["birth_region"]))
    return games


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_batched_env_plays_the_pettingzoo_game(name):
    params, expected = CONFIGS[name]
    p = GameParams(**params)
    rng = np.random.default_rng(sorted(CONFIGS).index(name))
    start = starts(p, EPISODES, rng)
    sizes = action_sizes(p)
    tables = {g: random_actions(sizes[g], p.max_cycles, EPISODES, rng) for g in ("dog", "sheep")}
    batched, birth = play_batched(p, start, tables)
    games = play_pettingzoo(p, start, batched)

    lengths = np.array([len(g[0]) for g in games])
    ended = batched["outcome"] != 0
    batched_lengths = ended.argmax(0) + 1
    assert ended.any(0).all(), "every batched game must end"
    np.testing.assert_array_equal(batched_lengths, lengths)
    outcomes = np.array([g[2] for g in games])
    np.testing.assert_array_equal(batched["outcome"][lengths - 1, np.arange(EPISODES)], outcomes)
    np.testing.assert_array_equal(birth, [g[3] for g in games])
    assert set(outcomes.tolist()) | ({TIMEOUT} & expected) == expected
    steps = np.arange(batched["rs"].shape[0])[:, None] < lengths[None, :]  # the steps each game took
    pz_rewards = np.zeros_like(batched["sheep_reward"], dtype=np.float64)
    pz_positions = np.zeros((3, *steps.shape))
    for i, (rewards, positions, _, _) in enumerate(games):
        pz_rewards[: len(rewards), i] = rewards
        pz_positions[:, : len(positions), i] = np.array(positions).T
    # The PettingZoo env's float64 rewards, rounded to the wrapper's float32.
    np.testing.assert_array_equal(batched["sheep_reward"][steps], pz_rewards[steps].astype(np.float32))
    np.testing.assert_array_equal(batched["dog_reward"], -batched["sheep_reward"])
    timeouts = (pz_rewards[steps] != 0) & (np.abs(pz_rewards[steps]) != 10)
    assert timeouts.any() == (TIMEOUT in expected)  # eq. 20 was exercised, or is off
    np.testing.assert_allclose(batched["rs"][steps], pz_positions[0][steps], rtol=0, atol=1e-6)
    for k, key in ((1, "theta_s"), (2, "theta_d")):
        gap = wrap(batched[key][steps] - pz_positions[k][steps], NUMPY)
        assert np.abs(gap).max() <= 1e-6, key


# -- layout -------------------------------------------------------------------------------
LAYOUTS = [
    ({}, True, False),
    (dict(sheep_action="continuous", dog_action="discrete"), True, True),
    (dict(sheep_action="discrete", n_deflections=11), False, False),
    (dict(sheep_action="fixed", dog_action="discrete"), False, True),
]


@pytest.mark.parametrize("params, categorical, state", LAYOUTS)
def test_specs_are_pettingzoo_wrappers_with_a_batch_dimension(params, categorical, state):
    wrapper = PettingZooWrapper(
        dogsheep_v0.parallel_env(**params), categorical_actions=categorical, return_state=state, device="cpu"
    )
    env = BatchedDogSheepEnv(5, categorical_actions=categorical, return_state=state, **params)
    assert env.batch_size == torch.Size([5])
    for spec in ("input_spec", "output_spec"):
        assert getattr(env, spec) == getattr(wrapper, spec).expand(5), spec
    assert env.reset_keys == wrapper.reset_keys and env.done_keys == wrapper.done_keys
    assert ("state" in env.observation_spec.keys()) == state


@pytest.mark.parametrize("params, categorical, state", LAYOUTS)
@pytest.mark.parametrize("n, dtype", [(1, torch.float64), (7, torch.float32)])
def test_check_env_specs(params, categorical, state, n, dtype):
    env = BatchedDogSheepEnv(n, dtype=dtype, categorical_actions=categorical, return_state=state, **params)
    check_env_specs(env, seed=0, break_when_any_done="both")


def test_collector_and_rollout_take_either_backend():
    params = GameParams(sheep_action="discrete", max_cycles=40)
    envs = [
        PettingZooWrapper(dogsheep_v0.parallel_env(**params.as_dict()), seed=0),
        BatchedDogSheepEnv(16, seed=0, **params.as_dict()),
    ]
    shapes = []
    for env in envs:
        collector = Collector(env, policy=None, frames_per_batch=64 * env.batch_size.numel(), total_frames=-1)
        batch = next(iter(collector))
        collector.shutdown()
        assert batch["next", "sheep", "reward"].shape[-2:] == (1, 1)
        leaves = [k for k in batch.keys(True, True) if k[-1] in ("observation", "action")]
        shapes.append({k: batch.get(k).shape[-2:] for k in leaves})
    assert shapes[0] == shapes[1]


@pytest.mark.xfail(
    raises=KeyError, strict=True,
    reason="TorchRL 0.14's rollout(break_when_all_done=True) pops only the root '_neg_step' and leaves the "
    "per-group ones, so batches with group done keys fail; the '_step' mask itself is exercised by the "
    "differential tests",
)
def test_rollout_until_all_done_holds_the_finished_games():
    env = BatchedDogSheepEnv(8, seed=2, max_cycles=30)
    rollout = env.rollout(100, break_when_any_done=False, break_when_all_done=True)
    done = rollout["next", "done"].squeeze(-1)  # [N, steps]
    assert done[:, -1].all()
    first = done.int().argmax(-1)
    assert torch.equal(env.t.long(), first + 1)  # no game moved after its end
    outcome = rollout["next", "sheep", "info", "outcome"].squeeze(-1)
    assert torch.equal(outcome[torch.arange(8), first].long(), env.last_outcome)


def test_to_the_same_device_is_a_no_op():
    env = BatchedDogSheepEnv(3, seed=0)
    assert env.to("cpu") is env and env.device == torch.device("cpu")


def test_state_dtype_float32():
    env = BatchedDogSheepEnv(64, dtype="float32", seed=1)
    env.rollout(20, break_when_any_done=False)
    assert {getattr(env, k).dtype for k in ("rs", "theta_s", "theta_d", "t", "r_birth")} == {torch.float32}


# -- resets ---------------------------------------------------------------------------------
def state_of(env):
    return torch.stack([env.rs, env.theta_s, env.theta_d, env.t, env.r_birth]).clone()


def stepped(n=8, seed=0, steps=3, **params):
    """An env whose games have each taken ``steps`` random steps, and its last tensordict."""
    env = BatchedDogSheepEnv(n, seed=seed, **{"max_cycles": 1000, **params})
    td = env.reset(options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": math.pi})  # no game ends in 3 steps
    for _ in range(steps):
        td = env.step_mdp(env.rand_step(td))
    return env, td


@pytest.mark.parametrize("where", ["root", "dog", "sheep", "all three"])
def test_partial_reset_restarts_only_the_masked_games(where):
    env, td = stepped()
    before = state_of(env)
    mask = torch.tensor([True, False, False, True, False, False, False, True])
    keys = {"root": ["_reset"], "dog": [("dog", "_reset")], "sheep": [("sheep", "_reset")]}.get(where, env.reset_keys)
    for key in keys:
        td.set(key, mask.reshape(8, 1) if key == "_reset" else mask.reshape(8, 1, 1))
    obs_before = td["dog", "observation"].clone()
    td = env.reset(td)
    after = state_of(env)
    assert torch.equal(after[:, ~mask], before[:, ~mask])
    assert (after[3, mask] == 0).all() and torch.equal(after[0, mask], after[4, mask])  # t = 0, r_birth = rs
    assert not torch.isclose(after[0, mask], before[0, mask]).any()
    assert torch.equal(td["dog", "observation"][~mask], obs_before[~mask])
    assert (td["sheep", "observation"][mask][..., 4] == 0).all()
    assert not td["done"].any()


def test_reset_to_given_starts_for_all_or_masked_games():
    env = BatchedDogSheepEnv(4, seed=0)
    rs = np.array([0.0, 50.0, 120.0, 199.0])
    start = {"sheep_r": rs, "sheep_theta": torch.tensor([0.1, 3.0, -3.0, 4.0]), "dog_theta": 2.5}
    td = env.reset(options=start)
    assert torch.equal(env.rs, torch.from_numpy(rs)) and torch.equal(env.r_birth, env.rs)
    assert torch.allclose(env.theta_s, torch.tensor([0.1, 3.0, -3.0, 4.0 - 2 * math.pi], dtype=torch.float64))
    assert (env.theta_d == 2.5).all()
    game = dogsheep_v0.parallel_env()
    for i in range(4):
        options = {"sheep_r": rs[i], "sheep_theta": float(start["sheep_theta"][i]), "dog_theta": 2.5}
        obs, info = game.reset(options=options)
        assert np.array_equal(td["sheep", "observation"][i, 0].numpy(), obs[SHEEP])
        assert td["dog", "info", "birth_region"][i, 0] == info[DOG]["birth_region"]
    td = env.step_mdp(env.rand_step(td))
    td["_reset"] = torch.tensor([False, True, False, False]).reshape(4, 1)
    env.reset(td, options={"sheep_r": 7.0, "sheep_theta": 0.0, "dog_theta": 0.0})
    assert env.rs[1] == 7.0 and env.t[1] == 0 and (env.t[[0, 2, 3]] == 1).all()


def test_constructor_start_is_used_for_every_reset_without_options():
    env = BatchedDogSheepEnv(3, start={"sheep_r": 10.0, "sheep_theta": 1.0, "dog_theta": -1.0})
    td = env.reset()
    for _ in range(2):
        env.rollout(30, break_when_any_done=False)  # restarts games as they end
        assert (env.r_birth == 10.0).all()
    env.reset(options={"sheep_r": 20.0, "sheep_theta": 0.0, "dog_theta": 0.0})
    assert (env.rs == 20.0).all()
    assert td["dog", "info", "t"].sum() == 0


@pytest.mark.parametrize(
    "options, message",
    [
        ({"sheep_r": 1.0, "sheep_theta": 0.0}, "dog_theta"),
        ({"sheep_r": 200.0, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": -1.0, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": 1.0, "sheep_theta": math.nan, "dog_theta": 0.0}, "sheep_theta"),
        ({"sheep_r": 1.0, "sheep_theta": 0.0, "dog_theta": [0.0, 1.0]}, "dog_theta"),
        ({"sheep_r": True, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": "far", "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
    ],
)
def test_bad_reset_options_raise(options, message):
    env = BatchedDogSheepEnv(3, seed=0)
    env.reset()
    before = state_of(env)
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)
    assert torch.equal(state_of(env), before)
    with pytest.raises(ValueError, match=message):
        BatchedDogSheepEnv(3, start=options)


def test_options_without_start_keys_mean_a_random_start():
    a, b = BatchedDogSheepEnv(5, seed=4), BatchedDogSheepEnv(5, seed=4)
    a.reset(options={"render": True})
    b.reset()
    assert torch.equal(state_of(a), state_of(b))


def test_lean_maybe_reset_matches_envbase_maybe_reset():
    runs = []
    for maybe_reset in (BatchedDogSheepEnv.maybe_reset, EnvBase.maybe_reset):
        env = BatchedDogSheepEnv(64, seed=3, return_state=True, max_cycles=20)
        actions = list(env.full_action_spec.keys(True, True))
        torch.manual_seed(0)
        td, out = env.reset(), []
        for _ in range(40):
            td = env.step(env.rand_action(td))
            ended = td["next", "done"].squeeze(-1)
            stepped_td = td.copy()
            td = maybe_reset(env, env.step_mdp(td))
            for key in env.reset_keys:
                td.pop(key, None)  # EnvBase.maybe_reset leaves them where nothing was reset
            out.append((stepped_td, td.copy(), ended))
        runs.append(out)
    assert sum(bool(ended.any()) for _, _, ended in runs[0]) > 10
    for (mine_step, mine, ended), (base_step, base, _) in zip(*runs):
        assert (mine_step == base_step).all()
        assert set(mine.keys(True, True)) == set(base.keys(True, True))
        # EnvBase pads what the env does not output (the actions) with zeros in
        # the restarted rows; the lean restart leaves them, as the policy writes them anew.
        assert (mine.exclude(*actions) == base.exclude(*actions)).all()
        assert (mine.select(*actions)[~ended] == base.select(*actions)[~ended]).all()


# -- seeding and spawns ---------------------------------------------------------------------
def test_seeding_reproduces_and_continues_the_stream():
    a, b = BatchedDogSheepEnv(6, seed=11), BatchedDogSheepEnv(6)
    b.set_seed(11)
    torch.manual_seed(0)
    ra = a.rollout(60, break_when_any_done=False)
    torch.manual_seed(0)
    rb = b.rollout(60, break_when_any_done=False)
    assert (ra == rb).all()
    first = state_of(a)
    a.reset()
    assert not torch.equal(state_of(a)[0], first[0])  # the stream goes on
    b.reset(seed=11)  # as PettingZooWrapper's reset(seed=...)
    fresh = BatchedDogSheepEnv(6, seed=11)
    fresh.reset()
    assert torch.equal(state_of(b), state_of(fresh))
    a.set_seed(12)
    b.set_seed(11)
    assert not torch.equal(a.reset()["sheep", "observation"], b.reset()["sheep", "observation"])
    unseeded = [BatchedDogSheepEnv(6) for _ in range(2)]
    for env in unseeded:
        env.reset()
    assert not torch.equal(state_of(unseeded[0]), state_of(unseeded[1]))  # seed=None: a random seed


@pytest.mark.parametrize("spawn, power", [("uniform_radius", 1), ("uniform_area", 2)])
def test_random_starts_follow_the_spawn_rule(spawn, power):
    env = BatchedDogSheepEnv(40_000, seed=5, sheep_spawn=spawn)
    env.reset()
    scaled = env.rs / env.params.radius
    assert abs((scaled**power).mean().item() - 0.5) < 0.01  # rs/R, resp. (rs/R)^2, is U[0, 1)
    assert abs((scaled ** (3 - power)).mean().item() - 0.5) > 0.05  # and the other rule is not
    assert (scaled >= 0).all() and (scaled < 1).all()
    for angle in (env.theta_s, env.theta_d):
        assert (angle >= -math.pi).all() and (angle <= math.pi).all() and abs(angle.mean().item()) < 0.05


# -- invalid input ---------------------------------------------------------------------------
def actions_for(env, dog=None, sheep=None):
    td = env.rand_action(TensorDict(batch_size=env.batch_size))
    for group, value in (("dog", dog), ("sheep", sheep)):
        if value is not None:
            td[group, "action"] = value
    return td


@pytest.mark.parametrize(
    "params, group, action",
    [
        ({}, "dog", torch.full((2, 1, 1), 1.5)),
        ({}, "dog", torch.full((2, 1, 1), math.nan)),
        ({}, "dog", torch.zeros((2, 1), dtype=torch.float32)),
        ({}, "dog", torch.zeros((2, 1, 1), dtype=torch.int64)),
        ({}, "sheep", torch.full((2, 1), 2)),
        ({}, "sheep", torch.full((2, 1), -1)),
        ({}, "sheep", torch.zeros((2, 1), dtype=torch.float32)),
        ({}, "sheep", torch.zeros((2, 1), dtype=torch.bool)),
        (dict(sheep_action="continuous"), "sheep", torch.tensor([[[0.0]], [[-1.01]]])),
        (dict(sheep_action="continuous"), "sheep", torch.full((2, 1, 1), math.inf)),
        (dict(dog_action="discrete"), "dog", torch.full((2, 1), 3)),
        (dict(sheep_action="discrete", n_deflections=5), "sheep", torch.tensor([[4], [5]])),
    ],
)
def test_invalid_actions_raise_naming_the_group(params, group, action):
    env = BatchedDogSheepEnv(2, seed=0, **params)
    env.reset()
    before = state_of(env)
    with pytest.raises(ValueError, match=f"group '{group}'"):
        env.step(actions_for(env, **{group: action}))
    assert torch.equal(state_of(env), before)


@pytest.mark.parametrize("action", [[[[0, 1, 1]], [[1, 0, 0]]], [[[0, 0, 0]], [[1, 0, 0]]], [[[0, 2, 0]], [[1, 0, 0]]]])
def test_invalid_one_hot_actions_raise(action):
    env = BatchedDogSheepEnv(2, dog_action="discrete", categorical_actions=False)
    env.reset()
    with pytest.raises(ValueError, match="group 'dog'"):
        env.step(actions_for(env, dog=torch.tensor(action)))
    before = env.theta_d.clone()
    env.step(actions_for(env, dog=torch.tensor([[[0, 1, 0]], [[0, 0, 1]]])))  # index 1: +Vd, index 2: -Vd
    turn = wrap(env.theta_d - before, torch_ops())
    assert torch.allclose(turn, torch.tensor([0.08, -0.08], dtype=torch.float64))


def test_missing_action_raises():
    env = BatchedDogSheepEnv(2)
    env.reset()
    td = actions_for(env)
    del td["sheep", "action"]
    with pytest.raises(ValueError, match="group 'sheep'"):
        env.step(td)


def test_stepping_a_finished_game_raises_until_it_is_reset():
    env = BatchedDogSheepEnv(2, seed=0)
    with pytest.raises(ValueError, match="reset"):
        env.step(actions_for(env))  # never reset
    td = env.reset(options={"sheep_r": 195.0, "sheep_theta": 0.0, "dog_theta": math.pi})
    td = env.step(actions_for(env, sheep=torch.zeros((2, 1), dtype=torch.int64)))
    assert td["next", "done"].all() and (env.last_outcome == int(Outcome.ESCAPED)).all()
    with pytest.raises(ValueError, match=r"finished games \[0, 1\]"):
        env.step(actions_for(env))
    td = env.maybe_reset(env.step_mdp(td))
    assert not td["done"].any() and (env.t == 0).all()
    env.step(td.update(actions_for(env)))
    assert (env.t == 1).all()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(num_envs=0), "num_envs"),
        (dict(dtype=torch.float16), "dtype"),
        (dict(speed="fast"), "unknown parameter"),
        (dict(radius=-1.0), "radius"),
        (dict(categorical_actions=1), "categorical_actions"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        BatchedDogSheepEnv(**{"num_envs": 2, **kwargs})


# -- games with their own parameters --------------------------------------------------------
# Per action-set pair, the parameters that vary between the games of one batch.
MIXED = {
    "attenuated-continuous": [
        dict(speed_ratio=1.5), dict(speed_ratio=4.0), dict(speed_ratio=2.5, timeout_reward=False),
        dict(radius=150.0, dog_speed=20.0, max_cycles=40), dict(dog_size=4.0, sheep_size=3.0, timeout_scale=0.3),
        dict(speed_ratio=0.8, timeout_reward=False),
    ],
    "fixed-discrete": [
        dict(sheep_action="fixed", dog_action="discrete", fixed_deflection=f, speed_ratio=eta, max_cycles=m)
        for f, eta, m in ((0.3, 2.0, 500), (math.pi / 2, 3.0, 25), (math.pi / 4, 1.5, 60))
    ],
    "continuous-continuous": [
        dict(sheep_action="continuous", speed_ratio=eta, timeout_reward=eta < 3.5, sheep_spawn="uniform_area")
        for eta in (1.5, 2.0, 3.0, 3.5, 4.5)
    ],
}


@pytest.mark.parametrize("name", sorted(MIXED))
def test_a_batch_of_games_with_their_own_parameters_plays_each_pettingzoo_game(name):
    """``BatchedDogSheepEnv(games=[...])``: game ``i`` of the batch is the
    PettingZoo game of ``games[i]``, the random starts (drawn by each game's own
    spawn rule and radius) included, step for step."""
    kinds = [GameParams(**kw) for kw in MIXED[name]]
    n = 240
    games = [kinds[i % len(kinds)] for i in range(n)]
    env = BatchedDogSheepEnv(games=games, seed=3)
    assert env.batch_size == torch.Size([n])
    sizes = action_sizes(games[0])
    rng = np.random.default_rng(11)
    steps = max(g.max_cycles for g in games)
    tables = {g: random_actions(sizes[g], steps, n, rng) for g in ("dog", "sheep")}
    td = env.reset()
    start = (env.rs.numpy().copy(), env.theta_s.numpy().copy(), env.theta_d.numpy().copy())
    birth = td["sheep", "info", "birth_region"].reshape(n).numpy().copy()
    radius = np.array([g.radius for g in games])
    assert ((start[0] >= 0) & (start[0] < radius)).all()
    running = torch.ones(n, 1, dtype=torch.bool)
    taken = {"dog": [], "sheep": []}
    rewards, outcomes = [], []
    for step in range(steps):
        for g in ("dog", "sheep"):
            td[g, "action"] = as_action(tables[g][step], sizes[g])
            taken[g].append(tables[g][step])
        td["_step"] = running.clone()
        td = env.step(td)
        rewards.append(td["next", "sheep", "reward"].reshape(n).numpy().copy())
        outcomes.append(td["next", "sheep", "info", "outcome"].reshape(n).numpy().copy())
        running &= ~td["next", "done"]
        if not running.any():
            break
        td = env.step_mdp(td)
    rewards, outcomes = np.stack(rewards), np.stack(outcomes)
    actions = {g: np.stack(v) for g, v in taken.items()}
    seen_outcomes = set()
    for i, p in enumerate(games):
        (pz_rewards, positions, outcome, pz_birth), = play_pettingzoo(
            p, tuple(s[i : i + 1] for s in start), {g: a[:, i : i + 1] for g, a in actions.items()})
        k = len(pz_rewards)
        assert outcomes[k - 1, i] == outcome and (outcomes[: k - 1, i] == 0).all(), i
        assert birth[i] == pz_birth, i
        np.testing.assert_array_equal(rewards[:k, i], np.float32(pz_rewards), err_msg=f"game {i}: {p}")
        seen_outcomes.add(outcome)
    assert {CAPTURED, ESCAPED} <= seen_outcomes


def test_a_batch_refuses_games_of_different_action_sets():
    with pytest.raises(ValueError, match="sheep_action differs"):
        BatchedDogSheepEnv(games=[GameParams(), GameParams(sheep_action="continuous")])
    with pytest.raises(ValueError, match="not both"):
        BatchedDogSheepEnv(games=[GameParams()], speed_ratio=3.0)


def test_mixed_games_observation_bounds_cover_every_game():
    env = BatchedDogSheepEnv(games=[GameParams(speed_ratio=1.5), GameParams(speed_ratio=4.0)], seed=0)
    check_env_specs(env)
    spec = env.full_observation_spec_unbatched["sheep", "observation"]
    one = BatchedDogSheepEnv(1, speed_ratio=1.5).full_observation_spec_unbatched["sheep", "observation"]
    other = BatchedDogSheepEnv(1, speed_ratio=4.0).full_observation_spec_unbatched["sheep", "observation"]
    assert torch.equal(spec.space.low, torch.minimum(one.space.low, other.space.low))
    assert torch.equal(spec.space.high, torch.maximum(one.space.high, other.space.high))
