"""The dog's best response to a given sheep (``oracle.solve_dog_response``): the
sheep's exploitability. Its DP never leaves a sheep more than eq. 11 does, nor
more than the game's value; its dog plays the real sheep and its roll-outs
agree with the DP; bad sheep are refused; the policy works in both dog action
sets and on torch batches. Every solve is small."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dogsheep_marl import evaluation, grading
from dogsheep_marl.analysis import oracle, oracle_recent
from dogsheep_marl.analysis.oracle import Resolution, solve, solve_best_dog, solve_dog_response
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, StraightSheep, TangentSheep

torch.set_num_threads(1)

SMALL = Resolution(n_theta=120, n_actions=9, refine=2, radial=1, n_dog_actions=9)
GAME = GameParams(speed_ratio=2.0, sheep_action="continuous")


def only_eq11(params, sheep):
    """The same sheep's margins against eq. 11 alone: the solver with no other candidates. Its
    own solver, changed in place, so kept out of the process's recent solutions (oracle_recent)."""
    oracle_recent.clear()
    solution = solve_dog_response(params, sheep, resolution=SMALL)
    solution.solver.candidates = np.empty(0)
    solution.solver.sweep(solution.solver.dog_table)
    oracle_recent.clear()
    return solution


@pytest.mark.parametrize("sheep", [StraightSheep, TangentSheep])
def test_the_best_dog_leaves_the_sheep_no_more_margin_than_eq11_anywhere(sheep):
    policy = sheep(GAME)
    best = solve_dog_response(GAME, policy, resolution=SMALL)
    eq11 = only_eq11(GAME, policy)
    tolerance = oracle.MARGIN_TOLERANCE * GAME.radius
    assert np.all(best.margin <= eq11.margin + tolerance)
    assert best.escape_probability() <= eq11.escape_probability()
    # Against eq. 11 alone the dog's table is eq. 11's choice at every node.
    grid = eq11.grid
    rs, dtheta = np.meshgrid(grid.rs, grid.dtheta, indexing="ij")
    np.testing.assert_array_equal(eq11.dog_table, oracle.scripted_dog(GAME)(rs, dtheta))


def test_no_sheep_keeps_more_than_the_game_value_against_its_best_dog():
    value = solve_best_dog(GAME, resolution=SMALL, cache=False).escape_probability()
    oracle_sheep = solve(GAME, resolution=SMALL, cache=False).policy()
    for sheep in (StraightSheep(GAME), TangentSheep(GAME), oracle_sheep):
        worst = solve_dog_response(GAME, sheep, resolution=SMALL)
        assert worst.escape_probability() <= value + 1e-3, sheep
    # The straight sheep is far from the value: its best dog (and eq. 11) catch it from a third of the starts.
    assert solve_dog_response(GAME, StraightSheep(GAME), resolution=SMALL).escape_probability() < value - 0.2


@pytest.mark.parametrize("sheep", [StraightSheep, TangentSheep])
def test_the_response_dog_played_against_the_real_sheep_agrees_with_the_dp(sheep):
    policy = sheep(GAME)
    solution = solve_dog_response(GAME, policy, resolution=SMALL)
    dog = solution.dog_policy()
    played = evaluation.evaluate(policy, dog, GAME, 3000, 5)
    against_eq11 = evaluation.evaluate(policy, ScriptedDog(GAME), GAME, 3000, 5)
    assert abs(played["escape_rate"] - solution.escape_probability()) < 0.03
    assert played["escape_rate"] <= against_eq11["escape_rate"] + 0.005  # it is at least eq. 11's match


def test_worst_case_is_the_stronger_of_the_sheeps_own_best_dog_and_the_min_max_dog():
    sheep = StraightSheep(GAME)
    graded = grading.worst_case(sheep, GAME, 500, 3)
    own = evaluation.evaluate(sheep, solve_dog_response(GAME, sheep).dog_policy(), GAME, 500, 3)["escape_rate"]
    min_max = evaluation.evaluate(sheep, solve_best_dog(GAME).dog_policy(), GAME, 500, 3)["escape_rate"]
    assert graded["against"] == {"best_response": own, "min_max_dog": min_max}
    assert graded["escape_rate"] == min(own, min_max) and graded["against"][graded["dog"]] == graded["escape_rate"]
    assert 0.0 <= graded["ci_low"] <= graded["escape_rate"] <= graded["ci_high"] <= 1.0
    assert graded["episodes"] == 500 and 0.0 <= graded["dp"] <= 1.0


def test_the_response_dog_acts_in_either_dog_action_set_and_on_torch_batches():
    discrete = GameParams(speed_ratio=2.5, sheep_action="discrete", n_deflections=21, dog_action="discrete")
    for params in (GAME, discrete):
        sheep = TangentSheep(params)
        dog = solve_dog_response(params, sheep, resolution=SMALL).dog_policy()
        starts = evaluation.start_states(64, params, 0)
        obs = evaluation.first_observations(starts, params)
        action = dog(obs)
        on_torch = dog(torch.as_tensor(obs))
        assert isinstance(on_torch, torch.Tensor)
        np.testing.assert_array_equal(on_torch.numpy(), action)
        if params.dog_action == "continuous":
            assert action.shape == (64, 1) and action.dtype == np.float32 and np.all(np.abs(action) <= 1)
        else:
            assert action.shape == (64,) and set(np.unique(action)) <= {0, 1, 2}
        assert evaluation.evaluate(sheep, dog, params, 200, 0)["episodes"] == 200


def test_a_dog_or_a_non_policy_is_refused_as_the_sheep():
    with pytest.raises(ValueError, match="must be a sheep policy"):
        solve_dog_response(GAME, ScriptedDog(GAME))
    with pytest.raises(ValueError, match="must be a sheep policy"):
        solve_dog_response(GAME, "tangent")
    with pytest.raises(ValueError, match="GameParams"):
        solve_dog_response({"speed_ratio": 2}, TangentSheep(GAME))
