"""The canonical evaluation plays exactly the PettingZoo game, on a fixed protocol."""

import json
from pathlib import Path
import math

import numpy as np
import pytest

from dogsheep_marl import cli, dogsheep_v0, evaluation
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import (
    KinematicSheep,
    RandomSheep,
    ScriptedDog,
    StraightSheep,
    TangentSheep,
)


# The CLI's oracle tables go to the session's temporary cache (tests/conftest.py), not the user's home:
# the tables these tests solve serve the later tests, and theirs these. The CLI's own game is at speed
# ratio 4, whose continuous table tests/test_grading.py and tests/test_population.py grade in too.


def play_in_pettingzoo(sheep, dog, params, starts):
    """The reference: one PettingZoo episode per start, agent by agent."""
    env = dogsheep_v0.parallel_env(**params.as_dict())
    out = {"outcome": [], "length": [], "sheep_return": [], "birth_region": []}
    for rs, ts, td in zip(*starts):
        obs, info = env.reset(options={"sheep_r": rs, "sheep_theta": ts, "dog_theta": td})
        region, total = info["sheep_0"]["birth_region"], 0.0
        while env.agents:
            actions = {"dog_0": dog(obs["dog_0"][None])[0], "sheep_0": sheep(obs["sheep_0"][None])[0]}
            obs, rewards, _, _, info = env.step(actions)
            total += rewards["sheep_0"]
        out["outcome"].append(info["sheep_0"]["outcome"])
        out["length"].append(info["sheep_0"]["t"])
        out["sheep_return"].append(total)
        out["birth_region"].append(region)
    return {k: np.array(v) for k, v in out.items()}


CASES = [
    ("continuous", "continuous", TangentSheep),
    ("continuous", "discrete", KinematicSheep),
    ("discrete", "continuous", StraightSheep),
    ("discrete", "discrete", TangentSheep),
    ("attenuated", "continuous", TangentSheep),
    ("fixed", "discrete", TangentSheep),
]


@pytest.mark.parametrize("sheep_action,dog_action,sheep_cls", CASES)
def test_batched_play_equals_pettingzoo_episodes(sheep_action, dog_action, sheep_cls):
    params = GameParams(sheep_action=sheep_action, dog_action=dog_action, speed_ratio=2.5)
    starts = evaluation.start_states(300, params, seed=7)
    sheep, dog = sheep_cls(params), ScriptedDog(params)
    fast = evaluation.play(sheep, dog, params, starts)
    slow = play_in_pettingzoo(sheep, dog, params, starts)
    np.testing.assert_array_equal(fast["outcome"], slow["outcome"])
    np.testing.assert_array_equal(fast["length"], slow["length"])
    np.testing.assert_array_equal(fast["birth_region"], slow["birth_region"])
    np.testing.assert_allclose(fast["sheep_return"], slow["sheep_return"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("sheep_action,dog_action,sheep_cls", CASES[::2])
def test_batched_torchrl_backend_equals_numpy_backend(sheep_action, dog_action, sheep_cls):
    params = GameParams(sheep_action=sheep_action, dog_action=dog_action, speed_ratio=2.5)
    starts = evaluation.start_states(2000, params, seed=11)
    sheep, dog = sheep_cls(params), ScriptedDog(params)
    fast = evaluation.play(sheep, dog, params, starts, backend="numpy")
    torchrl = evaluation.play(sheep, dog, params, starts, backend="batched")
    for key in ("outcome", "length", "birth_region"):
        np.testing.assert_array_equal(fast[key], torchrl[key])
    # The TorchRL env's rewards are float32, as PettingZooWrapper's are.
    np.testing.assert_allclose(fast["sheep_return"], torchrl["sheep_return"], rtol=0, atol=1e-4)


def test_unknown_backend_is_refused():
    params = GameParams(sheep_action="continuous")
    with pytest.raises(ValueError, match="backend='jax'"):
        evaluation.play(StraightSheep(params), ScriptedDog(params), params, evaluation.start_states(3, params), "jax")


def test_start_states_are_a_fixed_prefix_list():
    params = GameParams()
    small = evaluation.start_states(50, params, seed=3)
    large = evaluation.start_states(500, params, seed=3)
    for a, b in zip(small, large):
        np.testing.assert_array_equal(a, b[:50])
    other = evaluation.start_states(50, params, seed=4)
    assert not np.array_equal(small[0], other[0])
    rs, ts, td = large
    assert np.all((rs >= 0) & (rs < params.radius))
    assert np.all((ts >= -math.pi) & (ts < math.pi)) and np.all((td >= -math.pi) & (td < math.pi))


def test_uniform_area_spawn_puts_half_the_sheep_outside_r_over_sqrt2():
    params = GameParams(sheep_spawn="uniform_area")
    rs, _, _ = evaluation.start_states(20_000, params, seed=0)
    # P(rs > R/√2) = 1/2 under uniform area; binomial sd = 0.0035.
    assert abs(np.mean(rs > params.radius / math.sqrt(2)) - 0.5) < 0.015


def test_random_sheep_draws_from_its_own_seeded_stream():
    params = GameParams(sheep_action="continuous")
    dog = ScriptedDog(params)
    first = evaluation.evaluate(RandomSheep(params), dog, params, 2000, seed=5)
    again = evaluation.evaluate(RandomSheep(params, seed=123), dog, params, 2000, seed=5)
    assert first == again  # the protocol reseeds the policy from the evaluation seed
    other = evaluation.evaluate(RandomSheep(params), dog, params, 2000, seed=6)
    assert other["escape_rate"] != first["escape_rate"]


def test_summary_fields_and_protocol_version():
    params = GameParams(sheep_action="continuous")
    result = evaluation.evaluate(StraightSheep(params), ScriptedDog(params), params, 3000)
    assert result["protocol_version"] == evaluation.PROTOCOL_VERSION
    assert result["ci_low"] <= result["escape_rate"] <= result["ci_high"]
    assert math.isclose(result["escape_rate"] + result["capture_rate"] + result["truncation_rate"], 1.0)
    regions = result["by_birth_region"]
    assert sum(r["episodes"] for r in regions.values()) == 3000
    # Paper §4.2.2: nothing born in M1 escapes a dog that makes no mistake.
    assert regions["M1"]["escape_rate"] == 0.0


@pytest.mark.parametrize(
    "k,n,low,high",
    [(0, 10, 0.0, 0.27753), (5, 10, 0.23659, 0.76341), (81, 100, 0.72221, 0.87485)],
)
def test_wilson_interval_matches_hand_computed_values(k, n, low, high):
    lo, hi = evaluation.wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=2e-5) and hi == pytest.approx(high, abs=2e-5)


def test_policy_returning_bad_actions_is_refused():
    params = GameParams(sheep_action="continuous")

    def wild_sheep(obs):
        return np.full((obs.shape[0], 1), 2.0, np.float32)

    with pytest.raises(ValueError, match="sheep policy returned actions outside"):
        evaluation.evaluate(wild_sheep, ScriptedDog(params), params, 10)
    with pytest.raises(ValueError, match="n_episodes"):
        evaluation.start_states(0, params)


def test_cli_prints_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "sub" / "report.json"
    assert cli.main(["evaluate", "--episodes", "500", "--speed-ratio", "4", "--json", str(out), "--quiet"]) == 0
    table = capsys.readouterr().out
    for name in ("straight", "random", "kinematic", "tangent"):
        assert name in table
    report = json.loads(out.read_text())
    assert report["protocol_version"] == evaluation.PROTOCOL_VERSION
    assert report["params"]["speed_ratio"] == 4.0
    rows = report["results"]
    assert set(rows) == {"straight", "random", "kinematic", "tangent", "oracle"}
    assert rows["oracle"]["fraction_of_oracle"] == 1.0 and rows["oracle"]["regret_points"] == 0
    for row in rows.values():  # every row graded against the oracle played on the same starts
        assert row["oracle_escape_rate"] == rows["oracle"]["escape_rate"]
        assert row["fraction_of_oracle"] == pytest.approx(row["escape_rate"] / rows["oracle"]["escape_rate"])
        assert row["regret_points"] == pytest.approx(100 * (rows["oracle"]["escape_rate"] - row["escape_rate"]))
    assert "of oracle" in table and "regret" in table
    assert [p.name for p in out.parent.iterdir()] == ["report.json"]  # no temporary left


def test_cli_grades_each_action_set_against_its_own_oracle(tmp_path):
    out = tmp_path / "report.json"
    argv = ["evaluate", "--episodes", "300", "--sheep", "tangent", "--sheep-action", "fixed", "--json", str(out), "--quiet"]
    assert cli.main(argv) == 0
    row = json.loads(out.read_text())["results"]["tangent"]
    assert row["params"]["sheep_action"] == "fixed" and 0 < row["oracle_escape_rate"] <= 1
    assert cli.main([*argv, "--no-oracle"]) == 0
    row = json.loads(out.read_text())["results"]["tangent"]
    assert row["oracle_escape_rate"] is None and row["fraction_of_oracle"] is None


def test_cli_shows_each_rows_own_game(tmp_path, capsys):
    """A checkpoint is played in the game it was trained in, and its row says so."""
    ckpt = Path(__file__).resolve().parents[1] / "results" / "paper" / "checkpoints" / "dqn_eta2_seed0.pt"
    if not ckpt.is_file():
        pytest.skip("no shipped checkpoint")
    out = tmp_path / "r.json"
    assert cli.main(["evaluate", "--episodes", "200", "--sheep", f"checkpoint:{ckpt},straight", "--speed-ratio", "4",
                     "--quiet", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "speed_ratio=2.0, sheep_action=attenuated" in next(line for line in lines if line.startswith("checkpoint:"))
    assert "speed_ratio=4.0" in next(line for line in lines if line.startswith("straight"))
    rows = json.loads(out.read_text())["results"]
    assert rows[f"checkpoint:{ckpt}"]["params"]["speed_ratio"] == 2.0 and rows["straight"]["params"]["speed_ratio"] == 4.0


def test_cli_refuses_an_empty_sheep_list(capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["evaluate", "--sheep", ",", "--quiet"])
    assert err.value.code == 2 and "name at least one sheep" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["fig2"], ["escape-map", "--sheep", "kinematic"]])
def test_cli_plots_write_png(command, tmp_path):
    out = tmp_path / "plot.png"
    assert cli.main([*command, "--speed-ratio", "4", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        cli.main([*command, "--out", str(tmp_path / "plot.jpg")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.png"]


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--sheep", "wolf"], "unknown sheep 'wolf'"),
        (["--dog", "cat"], "unknown dog 'cat'"),
        (["--speed-ratio", "-1"], "speed_ratio"),
        (["--episodes", "0"], "n_episodes"),
    ],
)
def test_cli_bad_input_names_what_is_wrong(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["evaluate", "--quiet", *argv])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_keeps_the_traceback_of_an_error_that_is_not_bad_input(monkeypatch):
    """Bad input is a one-line error; a ValueError raised while the work runs is a bug and is not hidden."""
    from dogsheep_marl import grading

    def broken(*args, **kwargs):
        raise ValueError("a bug deep in the grade")

    monkeypatch.setattr(grading, "grade", broken)
    with pytest.raises(ValueError, match="a bug deep in the grade"):
        cli.main(["evaluate", "--quiet", "--episodes", "10", "--sheep", "straight", "--no-oracle"])


def test_cli_leaves_a_too_large_oracle_out_of_the_default_table_and_says_so(capsys, monkeypatch):
    monkeypatch.setenv("DOGSHEEP_ORACLE_MAX_MB", "1")  # the default game's tables are about 2 MB
    assert cli.main(["evaluate", "--quiet", "--episodes", "50"]) == 0
    captured = capsys.readouterr()
    assert "the oracle is left out of this table" in captured.err and "DOGSHEEP_ORACLE_MAX_MB" in captured.err
    assert "\noracle " not in captured.out and "straight" in captured.out
    with pytest.raises(SystemExit) as err:  # asked for by name, it is refused in one line
        cli.main(["evaluate", "--quiet", "--episodes", "50", "--sheep", "oracle"])
    assert err.value.code == 2 and "too large" in capsys.readouterr().err
