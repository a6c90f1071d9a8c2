"""``dogsheep_marl.grade`` (``dogsheep_marl/adapters.py``): any kind of sheep
policy graded in one call, the SB3 ``VecEnv`` adapter, and
``examples/sb3_dqn.py`` run end to end on a tiny budget."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

import dogsheep_marl
from dogsheep_marl import adapters, evaluation, grading
from dogsheep_marl.analysis import oracle
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import AwaySheep, ScriptedDog

torch.set_num_threads(1)
sb3 = pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[1]
N = 2000  # episodes per grade here
GAME = dict(speed_ratio=2.0, sheep_action="attenuated")


def away_rule(obs):
    """The away sheep of the two-action sets as a plain function: 1 (turn
    positive) when Δθ ≥ 0, as :class:`AwaySheep` decides."""
    return (np.asarray(obs)[:, 3] >= 0).astype(np.int64)


def check_sane(g, n=N):
    assert g["episodes"] == n
    assert 0.0 <= g["escape_ci_low"] <= g["escape_rate"] <= g["escape_ci_high"] <= 1.0
    assert 0.0 < g["oracle_escape_rate"] <= 1.0 and g["fraction_of_oracle"] is not None
    assert g["regret_points_low"] <= g["regret_points"] <= g["regret_points_high"]
    assert set(g["baselines"]) == {"straight", "random", "away"}
    assert g["dp"]["resolution_error"] is None  # not measured by default
    assert grading.format_grade(g)


@pytest.fixture(scope="module")
def away_grade():
    return dogsheep_marl.grade(AwaySheep(GameParams(**GAME)), episodes=N, **GAME)


def test_project_policy_and_equivalent_forms(away_grade):
    check_sane(away_grade)
    assert away_grade["escape_rate"] == away_grade["baselines"]["away"]
    # The same decisions as a callable, as (N, 1) ints, one-hot rows and a torch tensor, adapted and
    # played on the first 500 starts (a grade's fixed cost is the DP's integrals, about 2 s).
    forms = [away_rule, lambda o: away_rule(o)[:, None], lambda o: np.eye(2, dtype=np.int64)[away_rule(o)],
             lambda o: torch.as_tensor(away_rule(o))]
    params = GameParams(**GAME)
    for form in forms:
        sheep = adapters.as_sheep_policy(form, params)
        assert evaluation.evaluate(sheep, ScriptedDog(params), params, 500)["escape_rate"] == \
            away_grade["paper"]["escape_rate"]
    assert dogsheep_marl.grade(away_rule, episodes=N, **GAME)["escape_rate"] == away_grade["escape_rate"]


def test_oracle_policy_has_no_regret():
    g = dogsheep_marl.grade(oracle.solve(GameParams(**GAME)).policy(), episodes=N, **GAME)
    check_sane(g)
    assert g["regret_points"] == 0.0 and g["fraction_of_oracle"] == 1.0 and g["beats_oracle"] == 0


class AwayNet(nn.Module):
    def forward(self, x):
        return (x[:, 3] >= 0).long()


def test_tensordict_modules(away_grade):
    module = TensorDictModule(AwayNet(), in_keys=["observation"], out_keys=["action"])
    assert dogsheep_marl.grade(module, episodes=N, **GAME)["escape_rate"] == away_grade["escape_rate"]
    # A tiny untrained continuous actor: a nested observation in_key, "action" not the first out_key.
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(7, 8), nn.Tanh(), nn.Linear(8, 2), nn.Tanh())
    actor = TensorDictModule(net, in_keys=[("sheep", "observation")], out_keys=["hidden"])
    actor2 = TensorDictModule(lambda h: (h, h[:, :1]), in_keys=["hidden"], out_keys=["hidden", "action"])
    game = GameParams(speed_ratio=2.0, sheep_action="continuous")
    sheep = adapters.as_sheep_policy(TensorDictSequential(actor, actor2), game)
    obs = evaluation.first_observations(evaluation.start_states(5, game), game)
    actions = sheep(obs)
    assert actions.shape == (5, 1) and actions.dtype == np.float32
    with torch.no_grad():
        expected = net(torch.as_tensor(obs))[:, :1].numpy()
    np.testing.assert_array_equal(actions, expected)
    assert evaluation.evaluate(sheep, ScriptedDog(game), game, 200)["episodes"] == 200


def test_sb3_model():
    envs = gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", num_envs=4, vectorization_mode="vector_entry_point",
                              **GAME)
    model = sb3.DQN("MlpPolicy", adapters.sb3_vec_env(envs), seed=0, policy_kwargs=dict(net_arch=[8]))
    check_sane(dogsheep_marl.grade(model, episodes=N, **GAME))
    with pytest.raises(ValueError, match=r"action space is Discrete\(2\).*'continuous' needs Box"):
        dogsheep_marl.grade(model, speed_ratio=2.0, sheep_action="continuous")


def test_sb3_vec_env_semantics():
    """SB3's convention on the vector env: from a fixed start every episode is
    the single env's episode (return, length, final observation), and the
    observation given on the step a game ends is the next start's."""
    start = {"sheep_r": 60.0, "sheep_theta": 1.0, "dog_theta": 0.5}
    single = gymnasium.make("dogsheep_marl:SheepVsDog-v0", start=start, **GAME)
    first, _ = single.reset(seed=0)
    total, length, done = 0.0, 0, False
    while not done:
        final, reward, terminated, truncated, _ = single.step(1)
        total, length, done = total + reward, length + 1, terminated or truncated
    from stable_baselines3.common.vec_env import VecMonitor

    envs = gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", num_envs=3, vectorization_mode="vector_entry_point",
                              start=start, **GAME)
    venv = VecMonitor(adapters.sb3_vec_env(envs))
    venv.seed(0)
    np.testing.assert_array_equal(venv.reset(), np.repeat(first[None], 3, 0))
    episodes = 0
    for _ in range(2 * length):
        obs, rewards, dones, infos = venv.step(np.ones(3, np.int64))
        assert rewards.dtype == np.float32
        for i in np.flatnonzero(dones):
            episodes += 1
            assert infos[i]["episode"]["l"] == length
            assert infos[i]["episode"]["r"] == pytest.approx(total, abs=1e-5)
            np.testing.assert_array_equal(infos[i]["terminal_observation"], final)
            np.testing.assert_array_equal(obs[i], first)
    assert episodes == 6


def test_errors_come_before_the_long_run():
    calls = []

    def four_features(obs):
        calls.append(len(obs))
        return (obs @ np.ones((4, 1))).astype(np.int64)

    with pytest.raises(ValueError, match=r"failed on a batch of observations of shape \(8, 7\), dtype float32"):
        dogsheep_marl.grade(four_features, **GAME)
    assert calls == [8]  # only the probe
    with pytest.raises(ValueError, match=r"failed on a batch of observations of shape \(8, 7\)"):
        dogsheep_marl.grade(TensorDictModule(nn.Linear(4, 2), in_keys=["observation"], out_keys=["action"]), **GAME)
    with pytest.raises(ValueError, match="wrap it in a tensordict.nn.TensorDictModule"):
        dogsheep_marl.grade(nn.Linear(7, 2), **GAME)
    bad_actions = {
        "q-values": (lambda o: np.zeros((len(o), 2), np.float32), r"float32.*Q-values\? return their argmax"),
        "floats": (lambda o: np.zeros(len(o)), r"dtype float64 for a batch of 8 observations; sheep_action='attenuated' expects integers"),
        "bools": (lambda o: np.ones(len(o), bool), "dtype bool"),
        "batch": (lambda o: np.zeros(len(o) + 1, np.int64), r"shape \(9,\)"),
        "range": (lambda o: np.full(len(o), 2), r"the value \[2\] at index 0"),
        "pair": (lambda o: (away_rule(o), None), r"tuple of 2 \(an SB3-style"),
    }
    for policy, message in bad_actions.values():
        with pytest.raises(ValueError, match=message):
            dogsheep_marl.grade(policy, **GAME)
    continuous = dict(speed_ratio=2.0, sheep_action="continuous")
    with pytest.raises(ValueError, match=r"the value \[1.5\] at index 0.*expects floats of shape \(8, 1\)"):
        dogsheep_marl.grade(lambda o: np.full((len(o), 1), 1.5, np.float32), **continuous)
    with pytest.raises(ValueError, match="expects floats"):
        dogsheep_marl.grade(away_rule, **continuous)
    with pytest.raises(ValueError, match="at index 0"):
        dogsheep_marl.grade(lambda o: np.full(len(o), np.nan, np.float32), **continuous)


def test_wrong_policies_and_games():
    with pytest.raises(ValueError, match="plays the dog"):
        dogsheep_marl.grade(ScriptedDog(GameParams(**GAME)), **GAME)
    with pytest.raises(ValueError, match=r"made for another game.*'speed_ratio': \(3.0, 2.0\)"):
        dogsheep_marl.grade(AwaySheep(GameParams(speed_ratio=3.0)), **GAME)
    with pytest.raises(ValueError, match=r"unknown game parameter\(s\) \['speed_raito'\]"):
        dogsheep_marl.grade(away_rule, speed_raito=2.0)
    with pytest.raises(ValueError, match="invalid speed_ratio=-1"):
        dogsheep_marl.grade(away_rule, speed_ratio=-1)
    with pytest.raises(ValueError, match="invalid dog"):
        dogsheep_marl.grade(away_rule, dog=AwaySheep(GameParams(**GAME)), **GAME)
    with pytest.raises(TypeError, match="invalid policy=42"):
        dogsheep_marl.grade(42, **GAME)


def test_import_stays_light():
    code = ("import sys, dogsheep_marl; dogsheep_marl.grade; "
            "assert not {'torch', 'tensordict', 'stable_baselines3'} & set(sys.modules), sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_sb3_example_runs(tmp_path):
    out = tmp_path / "grade.json"
    # The oracle cache: the session's temporary one (tests/conftest.py), whose table of this game earlier tests solved.
    env = {**os.environ, "MPLCONFIGDIR": str(tmp_path / "mpl")}
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "sb3_dqn.py"), "--frames", "3000", "--num-envs",
                          "8", "--eval-episodes", "2000", "--json", str(out)], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "oracle on the same starts" in run.stdout
    result = json.loads(out.read_text())
    g = result["grade"]
    assert result["train_frames"] == 3000 and result["train_episodes"] > 0
    check_sane(g)
    # Better than the random sheep, not above the oracle beyond a few starts (the DP's resolution).
    assert g["baselines"]["random"] < g["escape_rate"] <= g["oracle_escape_rate"] + 0.005
