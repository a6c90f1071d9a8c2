"""The grade (dogsheep_marl.grading): paired against the oracle on the same starts, inside its metrics' ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dogsheep_marl import evaluation, grading
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import SHEEP_POLICIES, ScriptedDog, make_policy

N = 2000


def _grade(sheep, params, **kwargs):
    return grading.grade(sheep, params, None, N, 0, resolution_error=False, **kwargs)


@pytest.mark.parametrize("action_set", ["attenuated", "continuous", "fixed"])
def test_the_oracle_graded_as_a_policy_has_regret_zero_and_fraction_one(action_set):
    # At the default speed ratio, whose three default-resolution tables the session's other tests solve
    # anyway (each a second or more, the continuous one ten): the property holds at any speed ratio.
    params = GameParams(speed_ratio=2.0, sheep_action=action_set)
    g = _grade(solve(params).policy(), params)
    assert g["regret_points"] == 0 and g["fraction_of_oracle"] == 1 and g["beats_oracle"] == 0
    assert g["escape_rate"] == g["oracle_escape_rate"]
    assert g["regret_points_low"] <= 0 <= g["regret_points_high"]


@pytest.mark.parametrize("speed_ratio", [2.0, 4.0])
def test_no_named_sheep_beats_the_oracle_beyond_a_few_flagged_starts(speed_ratio):
    """The oracle is the best sheep up to the DP's resolution: the starts a named
    sheep escapes and the oracle does not are counted and flagged, and stay
    below 0.3% of the starts (measured: at most 12 in 10,000, the tangent sheep at η = 4)."""
    params = GameParams(speed_ratio=speed_ratio, sheep_action="continuous")
    for name in sorted(SHEEP_POLICIES):
        g = _grade(make_policy(name, params), params, baselines=False)
        assert g["oracle_flag"] == (g["beats_oracle"] > 0)
        assert g["beats_oracle"] <= 0.003 * N, name
        oracle_escapes = round(g["oracle_escape_rate"] * N)
        assert g["fraction_of_oracle"] <= 1 + g["beats_oracle"] / oracle_escapes, name
        assert not g["dp"]["above_dp"], name


def test_the_grade_is_the_canonical_evaluation_on_the_same_starts():
    params = GameParams(speed_ratio=2.0, sheep_action="continuous")
    sheep = make_policy("kinematic", params)
    g = _grade(sheep, params)
    direct = evaluation.evaluate(sheep, ScriptedDog(params), params, N, 0)
    assert (g["escape_rate"], g["escape_ci_low"], g["escape_ci_high"]) == (direct["escape_rate"], direct["ci_low"], direct["ci_high"])
    oracle = evaluation.evaluate(solve(params).policy(), ScriptedDog(params), params, N, 0)
    assert g["oracle_escape_rate"] == oracle["escape_rate"]
    paper = evaluation.evaluate(sheep, ScriptedDog(params), params, 500, 0)
    assert g["paper"]["episodes"] == 500 and g["paper"]["escape_rate"] == paper["escape_rate"]
    assert g["paper"]["mean_return"] == pytest.approx(paper["mean_return"])
    straight = evaluation.evaluate(make_policy("straight", params), ScriptedDog(params), params, N, 0)
    assert g["baselines"]["straight"] == straight["escape_rate"]


def test_the_robust_ceiling_shrinks_with_the_margin_and_never_exceeds_the_dp():
    params = GameParams(speed_ratio=4.5, sheep_action="attenuated")
    g = _grade(make_policy("away", params), params, baselines=False)
    dp = g["dp"]["escape_probability"]
    ceilings = [g["robust"][f"{k:g}"]["ceiling"] for k in grading.MARGINS]
    assert dp >= ceilings[0] >= ceilings[1] >= ceilings[2] >= 0
    starts = [g["robust"][f"{k:g}"]["starts"] for k in grading.MARGINS]
    assert starts == sorted(starts, reverse=True)
    assert solve(params).escape_probability(margin_above=0.0) == dp
    with pytest.raises(ValueError, match="margin_above"):
        solve(params).escape_probability(margin_above=-1)


def test_a_waiting_or_saturated_sheep_shows_in_the_grade():
    params = GameParams(speed_ratio=3.0, sheep_action="continuous")
    g = grading.grade(make_policy("away", params), params, None, 300, 0, oracle=False, baselines=False)  # a slow spiral
    assert g["saturation_rate"] == 1.0 and g["truncation_rate"] > 0.3
    quick = {"oracle": False, "baselines": False}
    assert grading.grade(make_policy("straight", params), params, None, 300, 0, **quick)["saturation_rate"] == 0.0
    two = params.replace(sheep_action="attenuated")
    assert grading.grade(make_policy("away", two), two, None, 300, 0, **quick)["saturation_rate"] is None


def test_the_away_sheep_turns_away_from_the_dog_as_far_as_the_set_allows():
    obs = np.zeros((2, 7), np.float32)
    obs[:, 0] = 0.5
    obs[:, 3] = [0.25, -0.25]  # the dog behind on one side, then the other
    assert make_policy("away", GameParams(sheep_action="continuous"))(obs).ravel().tolist() == [1.0, -1.0]
    assert make_policy("away", GameParams(sheep_action="attenuated"))(obs).tolist() == [1, 0]


def test_the_fine_resolution_gives_the_dps_error():
    params = GameParams(speed_ratio=2.0, sheep_action="attenuated")
    g = grading.grade(make_policy("away", params), params, None, 500, 0, baselines=False)
    fine = solve(params, resolution="fine").escape_probability()
    assert g["dp"]["resolution_error"] == pytest.approx(abs(fine - g["dp"]["escape_probability"]))
    assert g["dp"]["resolution"]["n_theta"] == 720


def test_no_oracle_for_a_dog_it_cannot_be_solved_for():
    params = GameParams(speed_ratio=2.0, sheep_action="continuous")

    def other_dog(obs):
        return np.zeros((obs.shape[0], 1), np.float32)

    g = grading.grade(make_policy("straight", params), params, other_dog, 300, 0, resolution_error=False)
    assert all(g[k] is None for k in grading.ORACLE_FIELDS)
    assert "not solved" in "\n".join(grading.format_grade(g))


@pytest.mark.parametrize("bad", [0, -5, 2.5, True])
def test_bad_episode_counts_are_refused(bad):
    params = GameParams()
    with pytest.raises(ValueError, match="n_episodes"):
        grading.grade(make_policy("away", params), params, None, bad)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 60), st.integers(0, 60), st.integers(0, 60), st.integers(0, 60))
def test_the_paired_interval_stays_in_range_and_holds_the_estimate(both, first, second, neither):
    n = both + first + second + neither
    low, high = grading.paired_difference_interval(both, first, second, neither)
    if n == 0:
        assert math.isnan(low) and math.isnan(high)
        return
    diff = (first - second) / n
    assert -1.0 <= low <= diff + 1e-12 and diff - 1e-12 <= high <= 1.0


def test_the_paired_interval_is_narrower_than_an_unpaired_one_for_correlated_pairs():
    # 1,000 pairs agreeing 990 times: the paired interval knows the difference is small.
    low, high = grading.paired_difference_interval(800, 8, 2, 190)
    assert 0 < high - low < 0.015
    assert low < 0.006 < high
