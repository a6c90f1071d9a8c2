"""The exact oracle: its DP against exhaustive search, its policy in the real
rules, best responses to other dogs, and its disk cache.

Every solve here is small (coarse resolutions) and uses a temporary cache
folder; the full-size validation is ``benchmarks/oracle_solve.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dogsheep_marl import evaluation, rules
from dogsheep_marl.analysis import oracle, oracle_cache, oracle_solver
from dogsheep_marl.analysis.oracle import OracleSheep, Resolution, dog_from_policy, solve
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, StraightSheep, TangentSheep
from dogsheep_marl.rules import Outcome

torch.set_num_threads(1)

SMALL = Resolution(n_theta=120, n_actions=9, refine=2, radial=1)


@pytest.fixture(autouse=True)
def tmp_cache(tmp_path, monkeypatch):
    folder = tmp_path / "oracle-cache"
    monkeypatch.setenv(oracle_cache.ENV_VAR, str(folder))
    return folder


@pytest.fixture(scope="module")
def continuous_solution(tmp_path_factory):
    params = GameParams(speed_ratio=2.0, sheep_action="continuous")
    return solve(params, resolution=SMALL, cache=tmp_path_factory.mktemp("module-cache"))


# -- the DP ---------------------------------------------------------------------------------
def exhaustive_margin(rs, dtheta, params):
    """The margin by searching every action sequence (no grid): the recursion
    of the module docstring, played to the rim."""
    actions = np.arange(float(params.n_deflections))
    s = oracle.scripted_dog(params)(rs, dtheta)[:, None]
    delta = rules.sheep_deflection(actions, rs[:, None], dtheta[:, None], params, NUMPY)
    rs1, theta_s1 = rules.move_sheep(rs[:, None], dtheta[:, None], delta, params, NUMPY)
    theta_d1 = np.broadcast_to(rules.move_dog(0.0, s, params, NUMPY), rs1.shape)
    q = rules.separation(rs1, theta_s1, theta_d1, params, NUMPY) - params.capture_distance
    going = rs1 < params.radius
    if going.any():
        later = exhaustive_margin(rs1[going], rules.relative_angle(theta_s1[going], theta_d1[going], NUMPY), params)
        q[going] = np.minimum(q[going], later)
    return q.max(axis=1)


def test_dp_matches_exhaustive_search_on_a_short_game():
    # R/vs = 2.5: at most 7 steps, so all 5^7 action sequences can be searched.
    params = GameParams(radius=10.0, dog_speed=8.0, dog_size=2.5, sheep_size=2.5,
                        sheep_action="discrete", n_deflections=5)
    solution = solve(params, resolution=Resolution(n_theta=360, radial=16), cache=False)
    rng = np.random.default_rng(1)
    rs, dtheta = rng.uniform(0, params.radius, 300), rng.uniform(-math.pi, math.pi, 300)
    exact = exhaustive_margin(rs, dtheta, params)
    dp = solution.value(rs, dtheta)
    assert 0.2 < np.mean(exact > 0) < 0.9  # both outcomes occur
    assert np.mean((dp > 0) == (exact > 0)) >= 0.99
    error = np.abs(dp - exact)
    assert np.median(error) < 0.01 and np.percentile(error, 90) < 0.2


def test_margin_plus_capture_distance_does_not_depend_on_it(continuous_solution):
    # m + c is the largest capture distance the sheep still escapes: plays go on
    # through captures, so the tables for c = 20 and c = 4 differ by 16 exactly.
    params = continuous_solution.params.replace(dog_size=2.0, sheep_size=2.0)
    other = solve(params, resolution=SMALL, cache=False)
    np.testing.assert_allclose(continuous_solution.margin + 20.0, other.margin + 4.0, atol=2e-4)


def test_mirror_symmetry_of_the_scripted_game(continuous_solution):
    margin = continuous_solution.margin
    mirrored = margin[:, (-np.arange(margin.shape[1])) % margin.shape[1]]
    np.testing.assert_allclose(margin, mirrored, atol=1e-4)


def test_obvious_states(continuous_solution):
    R = continuous_solution.params.radius
    # Just inside the rim right in front of the dog: caught; opposite it: free.
    assert not continuous_solution.escapable(R - 1.0, 0.0)
    assert continuous_solution.escapable(R - 1.0, math.pi)
    assert continuous_solution.escapable(0.0, math.pi)
    assert continuous_solution.steps_to_go(R - 1.0, math.pi) == pytest.approx(1.0)


def test_escape_probability_falls_as_the_dog_gets_faster():
    rates = [solve(GameParams(speed_ratio=eta, sheep_action="continuous"), resolution=SMALL, cache=False)
             .escape_probability(n=512) for eta in (1.5, 2.0, 3.0)]
    assert rates[0] > rates[1] > rates[2] > 0


def test_quadrature_agrees_with_monte_carlo_over_the_protocol_starts(continuous_solution):
    for spawn in ("uniform_radius", "uniform_area"):
        params = continuous_solution.params.replace(sheep_spawn=spawn)
        rs, theta_s, theta_d = evaluation.start_states(20_000, params, seed=2)
        monte_carlo = np.mean(continuous_solution.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY)))
        exact = continuous_solution.escape_probability(spawn, n=1024)
        assert abs(monte_carlo - exact) < 4 * math.sqrt(exact * (1 - exact) / rs.size)
        assert abs(continuous_solution.escape_probability(spawn, n=256) - exact) < 0.005


@settings(max_examples=60, deadline=None)
@given(rs=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12),
       dtheta=st.lists(st.floats(-20.0, 20.0), min_size=1, max_size=12))
def test_the_product_stencil_is_the_stencil_of_every_point_of_the_product(continuous_solution, rs, dtheta):
    grid = continuous_solution.grid
    rs = np.array(rs + [0.0, 1.0]) * grid.radius  # the centre and the rim among them
    dtheta = np.array(dtheta + [math.pi, -math.pi, 0.0])
    every = grid.stencil(*np.broadcast_arrays(rs[:, None], dtheta[None, :]))
    product = grid.product_stencil(rs, dtheta)
    for a, b in zip(every, product):  # element for element, to the bit
        assert a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("n", [2048, 300])
def test_the_integral_is_the_same_as_interpolating_every_point(continuous_solution, n):
    """escape_probability's margins (on the product stencil) are the margins interpolated at
    every integration point, chunk by chunk, as the integral computed them before it."""
    for spawn in ("uniform_radius", "uniform_area"):
        p = continuous_solution.params.replace(sheep_spawn=spawn)
        u = (np.arange(n) + 0.5) / n
        rows = max(1, oracle_solver.POINTS_PER_CHUNK // n)
        parts = []
        for start in range(0, n, rows):
            rs, theta_s, theta_d = rules.start_from_uniforms(u[start:start + rows, None], u[None, :], 0.5, p, NUMPY)
            parts.append(continuous_solution.value(rs, rules.relative_angle(theta_s, theta_d, NUMPY)).ravel())
        every = np.concatenate(parts)
        probability = continuous_solution.escape_probability(spawn, n=n)
        assert np.array_equal(continuous_solution._integration_margins[(spawn, n)], every)
        assert probability == np.count_nonzero(every > 0) / (n * n)


# -- the policy in the real rules ---------------------------------------------------------
@pytest.mark.parametrize("sheep_action,eta,dog_action", [
    ("continuous", 2.0, "continuous"), ("continuous", 3.5, "continuous"), ("attenuated", 3.0, "continuous"),
    ("fixed", 2.5, "continuous"), ("discrete", 3.0, "discrete"),
])
def test_oracle_sheep_realises_the_dp_in_the_rules(sheep_action, eta, dog_action):
    params = GameParams(speed_ratio=eta, sheep_action=sheep_action, dog_action=dog_action, n_deflections=21)
    solution = solve(params, resolution=SMALL)
    starts = evaluation.start_states(3000, params, seed=5)
    played = evaluation.play(solution.policy(), ScriptedDog(params), params, starts)
    escaped = played["outcome"] == Outcome.ESCAPED
    rs, theta_s, theta_d = starts
    predicted = solution.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
    assert np.mean(predicted == escaped) >= 0.98
    assert not np.any(played["outcome"] == Outcome.TRUNCATED)
    others = [TangentSheep(params)]
    if sheep_action in ("continuous", "discrete"):  # the two-action sets cannot run straight
        others.append(StraightSheep(params))
    for named in others:
        theirs = evaluation.play(named, ScriptedDog(params), params, starts)["outcome"] == Outcome.ESCAPED
        assert escaped.mean() >= theirs.mean() - 0.005


def test_oracle_sheep_does_not_dawdle_where_truncation_would_bite():
    # At η = 4 the longest play is (R/vs)² = 2500 steps and the quickest way out
    # of the centre about 155; with 170 allowed, a sheep that only maximised its
    # margin is truncated in about 13 of these 2000 starts.
    params = GameParams(speed_ratio=4.0, sheep_action="continuous", max_cycles=170)
    solution = solve(params, resolution=SMALL)
    starts = evaluation.start_states(2000, params, seed=3)
    played = evaluation.play(solution.policy(), ScriptedDog(params), params, starts)
    assert not np.any(played["outcome"] == Outcome.TRUNCATED)
    escaped = played["outcome"] == Outcome.ESCAPED
    assert escaped.mean() > 0.5
    rs, theta_s, theta_d = starts
    planned = solution.steps_to_go(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
    assert np.median(np.abs(played["length"][escaped] - planned[escaped])) < 1.0


@pytest.mark.parametrize("sheep_action", ["continuous", "discrete", "attenuated", "fixed"])
def test_oracle_sheep_speaks_numpy_and_torch(sheep_action):
    params = GameParams(speed_ratio=2.5, sheep_action=sheep_action, n_deflections=11)
    sheep = solve(params, resolution=SMALL).policy()
    assert isinstance(sheep, OracleSheep) and sheep.agent == "sheep"
    rs, theta_s, theta_d = evaluation.start_states(64, params, seed=0)
    dtheta = rules.relative_angle(theta_s, theta_d, NUMPY)
    obs = np.stack(rules.observation(rs, dtheta, 0 * rs, rs, params, NUMPY), axis=-1).astype(np.float32)
    a_np = sheep(obs)
    a_torch = sheep(torch.from_numpy(obs))
    assert isinstance(a_torch, torch.Tensor)
    np.testing.assert_array_equal(a_np, a_torch.numpy())
    if sheep_action == "continuous":
        assert a_np.shape == (64, 1) and a_np.dtype == np.float32 and np.all(np.abs(a_np) <= 1)
    else:
        n = 11 if sheep_action == "discrete" else 2
        assert a_np.shape == (64,) and a_np.dtype == np.int64 and np.all((a_np >= 0) & (a_np < n))


# -- other dogs ------------------------------------------------------------------------------
def test_best_response_to_other_dogs(continuous_solution):
    params = continuous_solution.params
    standing = solve(params, dog=lambda rs, dtheta: np.zeros_like(rs), resolution=SMALL, cache=False)
    assert standing.escape_probability(n=512) > continuous_solution.escape_probability(n=512) + 0.05
    # A dog seen through its observations (float32) is the scripted dog again.
    seen = solve(params, dog=dog_from_policy(ScriptedDog(params), params), resolution=SMALL, cache=False)
    assert seen.escape_probability(n=512) == pytest.approx(continuous_solution.escape_probability(n=512), abs=2e-3)
    # Its oracle sheep plays against the dog it was solved for.
    starts = evaluation.start_states(1000, params, seed=4)
    lazy_dog = lambda obs: np.zeros((obs.shape[0], 1), np.float32)  # noqa: E731
    lazy = solve(params, dog=dog_from_policy(lazy_dog, params), resolution=SMALL, cache=False)
    outcome = evaluation.play(lazy.policy(), lazy_dog, params, starts)["outcome"]
    assert np.mean(outcome == Outcome.ESCAPED) >= standing.escape_probability(n=512) - 0.03


def test_time_features_are_frozen_at_the_given_values():
    params = GameParams(max_cycles=400)
    reads_time = lambda obs: obs[:, 4:5]  # noqa: E731  (t / max_cycles as the action)
    reads_birth = lambda obs: obs[:, 5:6]  # noqa: E731  (r_birth / R)
    rs, dtheta = np.array([10.0, 150.0]), np.array([0.5, -2.0])
    np.testing.assert_allclose(dog_from_policy(reads_time, params, t=100)(rs, dtheta), 0.25)
    np.testing.assert_allclose(dog_from_policy(reads_birth, params)(rs, dtheta), rs / 200, rtol=1e-6)
    np.testing.assert_allclose(dog_from_policy(reads_birth, params, r_birth=50)(rs, dtheta), 0.25)


# -- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("fields", [{"n_theta": 7}, {"n_theta": 101}, {"n_actions": 8}, {"refine": -1},
                                    {"radial": 0}, {"n_theta": 2.0}, {"n_actions": 1025, "refine": 12}])
def test_bad_resolutions_are_refused(fields):
    with pytest.raises(ValueError, match="Resolution"):
        Resolution(**fields)


def test_bad_arguments_are_refused(continuous_solution):
    params = GameParams()
    with pytest.raises(ValueError, match="params"):
        solve({"speed_ratio": 2.0})
    with pytest.raises(ValueError, match="resolution"):
        solve(params, resolution="huge")
    with pytest.raises(ValueError, match="safety"):
        solve(params, resolution=SMALL, safety=0.0)
    with pytest.raises(ValueError, match="dog"):
        solve(params, dog=lambda rs, dtheta: np.ones(3), resolution=SMALL, cache=False)
    with pytest.raises(ValueError, match="dog"):
        solve(params, dog=lambda rs, dtheta: 2.0 + 0 * rs, resolution=SMALL, cache=False)
    with pytest.raises(ValueError, match="rs"):
        continuous_solution.value(-1.0, 0.0)
    with pytest.raises(ValueError, match="rs"):
        continuous_solution.escapable(201.0, 0.0)
    with pytest.raises(ValueError, match="dtheta"):
        continuous_solution.value(1.0, math.nan)
    with pytest.raises(ValueError, match="n="):
        continuous_solution.escape_probability(n=0)
    with pytest.raises(ValueError, match="sheep_spawn"):
        continuous_solution.escape_probability("everywhere")


# -- the cache -------------------------------------------------------------------------------
def cached_files(folder):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_cache_is_written_once_and_read_back(tmp_cache, monkeypatch):
    params = GameParams(speed_ratio=3.0, sheep_action="fixed")
    first = solve(params, resolution=SMALL)
    assert cached_files(tmp_cache) == [f"{first.key}.npz"]

    def no_sweep(*args, **kwargs):
        raise AssertionError("solved again instead of reading the cache")

    monkeypatch.setattr(oracle.Solver, "sweep", no_sweep)
    again = solve(params, resolution=SMALL)
    np.testing.assert_array_equal(again.margin, first.margin)
    np.testing.assert_array_equal(again.steps_to_go(100.0, 1.0), first.steps_to_go(100.0, 1.0))
    # Fields the tables do not depend on share the file.
    irrelevant = {"max_cycles": 50, "timeout_reward": False, "sheep_spawn": "uniform_area",
                  "dog_size": 5.0, "sheep_size": 15.0}  # the same c = 20
    solve(params.replace(**irrelevant), resolution=SMALL)
    assert len(cached_files(tmp_cache)) == 1


@pytest.mark.parametrize("change", [
    {"params": {"speed_ratio": 3.5}}, {"params": {"dog_size": 4.0}}, {"params": {"fixed_deflection": 0.5}},
    {"params": {"dog_action": "discrete"}}, {"params": {"radius": 150.0}}, {"params": {"dog_speed": 12.0}},
    {"resolution": Resolution(n_theta=122, n_actions=9, refine=2)}, {"safety": 0.5},
    {"dog": lambda rs, dtheta: np.zeros_like(rs)},
])
def test_cache_key_holds_everything_that_matters(change):
    params = GameParams(speed_ratio=3.0, sheep_action="fixed")
    base = solve(params, resolution=SMALL)
    kwargs = {"resolution": change.get("resolution", SMALL)}
    kwargs.update({k: v for k, v in change.items() if k in ("dog", "safety")})
    other = solve(params.replace(**change.get("params", {})), **kwargs)
    assert other.key != base.key


@pytest.mark.parametrize("damage", ["garbage", "truncated", "tampered"])
def test_corrupt_cache_file_is_reported_and_recomputed(tmp_cache, damage):
    params = GameParams(speed_ratio=3.0, sheep_action="attenuated")
    first = solve(params, resolution=SMALL)
    path = tmp_cache / f"{first.key}.npz"
    if damage == "garbage":
        path.write_bytes(b"not an npz file")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:2000])
    else:  # a readable file whose contents no longer match their checksum
        with np.load(path) as data:
            arrays = {name: data[name] for name in data.files}
        arrays["margin"] = arrays["margin"] + 1.0
        with open(path, "wb") as handle:
            np.savez(handle, **arrays)
    with pytest.warns(RuntimeWarning, match=path.name):
        again = solve(params, resolution=SMALL)
    np.testing.assert_array_equal(again.margin, first.margin)
    assert oracle_cache.load(first.key, tmp_cache) is not None  # rewritten whole


def test_a_write_that_dies_leaves_no_file(tmp_cache, monkeypatch):
    def dying_savez(handle, **arrays):
        handle.write(b"PK\x03\x04 half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(oracle_cache.np, "savez", dying_savez)
    with pytest.raises(KeyboardInterrupt):
        solve(GameParams(speed_ratio=3.0, sheep_action="fixed"), resolution=SMALL)
    assert cached_files(tmp_cache) == []


def test_cache_off_writes_nothing(tmp_cache):
    solve(GameParams(speed_ratio=3.0, sheep_action="fixed"), resolution=SMALL, cache=False)
    assert cached_files(tmp_cache) == []


# -- plots -----------------------------------------------------------------------------------
def test_plots_are_pngs(tmp_path, continuous_solution):
    from dogsheep_marl.analysis.plots import plot_escape_map, plot_fig2

    params = continuous_solution.params
    fig2 = plot_fig2(params, tmp_path / "fig2.png", solution=continuous_solution, pixels=120)
    escape = plot_escape_map(StraightSheep(params), params, tmp_path / "map.png", solution=continuous_solution,
                             n_rs=12, n_theta=24)
    for path in (fig2, escape):
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
