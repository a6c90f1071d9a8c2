"""The min-max dog (``oracle.solve_best_dog``): its DP against brute force, the
bound it gives (never more conceded than eq. 11 or any dog on its candidate
grid), its dog function against the tables, roll-outs in the real rules, its
policy, cache key, cost guard and the CLI's ``--dog best``.

Every solve is small; the full-size validation is ``benchmarks/best_dog.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dogsheep_marl import cli, evaluation, rules
from dogsheep_marl.analysis import oracle
from dogsheep_marl.analysis.oracle import OracleTooLarge, Resolution, solve, solve_best_dog
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import Outcome

torch.set_num_threads(1)

SMALL = Resolution(n_theta=120, n_actions=9, refine=2, radial=1, n_dog_actions=9)
GAMES = {
    "continuous": GameParams(speed_ratio=2.0, sheep_action="continuous"),
    "attenuated": GameParams(speed_ratio=3.0, sheep_action="attenuated"),
    "fixed": GameParams(speed_ratio=2.5, sheep_action="fixed"),
    "discrete": GameParams(speed_ratio=2.5, sheep_action="discrete", n_deflections=21, dog_action="discrete"),
}


@pytest.fixture(scope="module")
def solved():
    """Each game's min-max solution and eq. 11's oracle, solved once."""
    return {name: (solve_best_dog(p, resolution=SMALL, cache=False), solve(p, resolution=SMALL, cache=False))
            for name, p in GAMES.items()}


def node_states(grid, layer):
    return np.full(grid.n_theta, grid.rs[layer]), grid.dtheta.copy()


# -- the DP ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["continuous", "attenuated", "discrete"])
def test_pruned_min_max_is_the_brute_force_one(solved, name):
    best, _ = solved[name]
    solver = best.solver
    tolerance = oracle.MARGIN_TOLERANCE * best.params.radius
    for layer in (0, best.grid.n_layers // 3, best.grid.n_layers - 2):
        rs, dtheta = node_states(best.grid, layer)
        scripted = oracle.scripted_dog(best.params)(rs, dtheta)
        own = solver.look_ahead(rs, dtheta, scripted, layer + 1)[1].max(axis=1)
        every = np.stack([np.where(c == scripted, np.inf,
                                   solver.look_ahead(rs, dtheta, np.full(rs.shape, c), layer + 1)[1].max(axis=1))
                          for c in solver.candidates], axis=1)
        pick = np.argmin(every, axis=1)
        better = every[np.arange(rs.size), pick] < own - tolerance
        np.testing.assert_array_equal(best.dog_table[layer], np.where(better, solver.candidates[pick], scripted))
        np.testing.assert_array_equal(best.margin[layer],
                                      np.where(better, every[np.arange(rs.size), pick], own).astype(np.float32))


def test_with_no_candidates_but_eq11_it_is_the_oracle(monkeypatch):
    params = GAMES["attenuated"]
    monkeypatch.setattr(oracle, "dog_candidates", lambda p, r: np.empty(0))
    best = solve_best_dog(params, resolution=SMALL, cache=False)
    reference = solve(params, resolution=SMALL, cache=False)
    np.testing.assert_array_equal(best.margin, reference.margin)
    np.testing.assert_array_equal(best.solver.steps, reference.solver.steps)


@pytest.mark.parametrize("name", sorted(GAMES))
def test_best_dog_concedes_no_more_than_eq11(solved, name):
    best, scripted = solved[name]
    # Exact for action sets without refinement (the DP is monotone in its table); the continuous
    # set's refinement search is not, so allow it a rounding-sized excess.
    allowance = 1e-3 if best.params.sheep_action == "continuous" else 0.0
    assert np.all(best.margin <= scripted.margin + allowance)
    for spawn in ("uniform_radius", "uniform_area"):
        assert best.escape_probability(spawn, n=512) <= scripted.escape_probability(spawn, n=512)


@pytest.mark.parametrize("other", [
    lambda rs, dtheta: np.zeros_like(rs),  # stands still
    lambda rs, dtheta: 0.5 * np.where(dtheta < 0, -1.0, 1.0),  # half speed towards the sheep
    lambda rs, dtheta: np.where(dtheta < 0, 1.0, -1.0),  # runs the longer way round
])
def test_best_dog_beats_every_dog_on_its_candidate_grid(solved, other):
    best, _ = solved["attenuated"]  # two actions, no refinement: the bound is exact
    theirs = solve(best.params, dog=other, resolution=SMALL, cache=False)
    assert np.all(best.margin <= theirs.margin)
    assert best.escape_probability(n=512) <= theirs.escape_probability(n=512)


def test_the_best_dog_differs_from_eq11_where_it_gains(solved):
    best, scripted = solved["attenuated"]
    scripted_table = oracle.dog_on_grid(oracle.scripted_dog(best.params), best.grid)
    differs = best.dog_table != scripted_table
    assert differs.any()
    # Where it leaves eq. 11 it gains on eq. 11's own tables (up to float32 rounding), and somewhere clearly.
    assert np.all(best.margin[differs] <= scripted.margin[differs])
    assert np.any(best.margin[differs] < scripted.margin[differs] - 1.0)
    np.testing.assert_array_equal(best.dog_table[~differs], scripted_table[~differs])


# -- the dog function and the roll-outs -----------------------------------------------------
@pytest.mark.parametrize("name", ["continuous", "discrete"])
def test_best_response_to_the_dog_function_rebuilds_the_tables(solved, name):
    best, _ = solved[name]
    again = solve(best.params, dog=best.dog, resolution=SMALL, cache=False)
    np.testing.assert_array_equal(again.margin, best.margin)
    np.testing.assert_array_equal(again.solver.steps, best.solver.steps)


def test_dog_function_between_nodes_is_the_look_ahead(solved):
    best, _ = solved["attenuated"]
    rng = np.random.default_rng(3)
    rs, dtheta = rng.uniform(0, 199.0, 500), rng.uniform(-math.pi, math.pi, 500)
    s = best.dog(rs, dtheta)
    np.testing.assert_array_equal(s, best.solver.min_max(rs, dtheta)[0])
    np.testing.assert_array_equal(best.dog(rs, dtheta), s)  # the memo answers alike
    assert best.dog(rs[:1], dtheta[:1]).shape == (1,)


@pytest.mark.parametrize("name", ["continuous", "attenuated", "discrete"])
def test_oracle_sheep_against_the_best_dog_realises_the_value(solved, name):
    best, scripted = solved[name]
    params = best.params
    starts = evaluation.start_states(2000, params, seed=7)
    played = evaluation.play(best.policy(), best.dog_policy(), params, starts)
    escaped = played["outcome"] == Outcome.ESCAPED
    rs, theta_s, theta_d = starts
    predicted = best.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
    assert np.mean(predicted == escaped) >= 0.98
    assert not np.any(played["outcome"] == Outcome.TRUNCATED)
    against_eq11 = evaluation.play(scripted.policy(), ScriptedDog(params), params, starts)["outcome"]
    assert escaped.mean() <= np.mean(against_eq11 == Outcome.ESCAPED) + 0.01


@pytest.mark.parametrize("name", ["continuous", "discrete"])
def test_dog_policy_speaks_numpy_and_torch(solved, name):
    best, _ = solved[name]
    params = best.params
    starts = evaluation.start_states(50, params, seed=1)
    obs = evaluation.first_observations(starts, params)
    dog = best.dog_policy()
    action = dog(obs)
    torch_action = dog(torch.as_tensor(obs))
    assert isinstance(torch_action, torch.Tensor)
    np.testing.assert_array_equal(torch_action.numpy(), action)
    rs, dtheta, _ = oracle.decode(obs, params)
    s = best.dog(rs, dtheta)
    if params.dog_action == "continuous":
        assert action.shape == (50, 1) and action.dtype == np.float32
        np.testing.assert_array_equal(action[:, 0], s.astype(np.float32))
    else:
        assert action.shape == (50,) and action.dtype == np.int64
        np.testing.assert_array_equal(rules.dog_arc_fraction(action, params, NUMPY), s)


# -- cache, cost guard, resolution, CLI ------------------------------------------------------
def test_cache_is_read_back_and_keyed_apart(tmp_path, monkeypatch):
    params = GAMES["fixed"]
    first = solve_best_dog(params, resolution=SMALL, cache=tmp_path)
    assert first.key != solve(params, resolution=SMALL, cache=False).key

    def no_sweep(*args, **kwargs):
        raise AssertionError("solved again instead of reading the cache")

    monkeypatch.setattr(oracle.MinMaxSolver, "sweep", no_sweep)
    again = solve_best_dog(params, resolution=SMALL, cache=tmp_path)
    np.testing.assert_array_equal(again.margin, first.margin)
    np.testing.assert_array_equal(again.dog_table, first.dog_table)
    monkeypatch.undo()
    finer_dog = Resolution(n_theta=120, n_actions=9, refine=2, radial=1, n_dog_actions=11)
    assert solve_best_dog(params, resolution=finer_dog, cache=False).key != first.key
    discrete = params.replace(dog_action="discrete")  # n_dog_actions means nothing to a discrete dog
    assert solve_best_dog(discrete, resolution=SMALL, cache=False).key == \
        solve_best_dog(discrete, resolution=finer_dog, cache=False).key != first.key
    # solve's keys do not see n_dog_actions
    assert solve(params, resolution=finer_dog, cache=False).key == solve(params, resolution=SMALL, cache=False).key


def test_cost_guard_counts_the_dog_candidates():
    params = GameParams(speed_ratio=4.5, sheep_action="continuous")
    plain, best = oracle.estimate_cost(params), oracle.estimate_cost(params, best_dog=True)
    assert best.seconds > plain.seconds and best.bytes == 2 * plain.bytes
    assert any(name == "best_dog" for name, *_ in best.causes)
    with pytest.raises(OracleTooLarge, match=r"best_dog=33.*solve_best_dog\(\.\.\., allow_large=True\)"):
        solve_best_dog(params, max_seconds=1.0, cache=False)
    with pytest.raises(OracleTooLarge, match="best_dog"):
        oracle.check_cost(params, max_seconds=1.0, best_dog=True)


def test_even_dog_candidate_count_is_refused():
    with pytest.raises(ValueError, match="n_dog_actions"):
        Resolution(n_dog_actions=32)


def test_cli_plays_the_best_dog(monkeypatch, capsys):
    monkeypatch.setitem(oracle.RESOLUTIONS, "default", SMALL)
    dog = cli._make_dog("best", GAMES["attenuated"])
    assert isinstance(dog, oracle.BestDog)
    with pytest.raises(ValueError, match="best"):
        cli._make_dog("nobody", GAMES["attenuated"])
    assert cli.main(["evaluate", "--dog", "best", "--sheep", "tangent", "--sheep-action", "attenuated",
                     "--speed-ratio", "3", "--episodes", "200", "--no-oracle", "--quiet"]) == 0
    assert "dog: best" in capsys.readouterr().out
