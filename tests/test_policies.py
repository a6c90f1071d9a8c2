"""The named policies, exactly as the spec defines them (spec, *Named policies*),
on NumPy and torch batches of observations.

At the default parameters ``R = 200``, ``Vd = 16``, ``η = 2``: ``vs = 8``,
``r0 = 100``, and the dog's full step is ``Vd/R = 0.08`` rad.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dogsheep_marl import GameParams, dogsheep_v0
from dogsheep_marl.ops import NUMPY, SCALAR
from dogsheep_marl.policies import (
    DOG_POLICIES,
    SHEEP_POLICIES,
    KinematicSheep,
    RandomSheep,
    ScriptedDog,
    StraightSheep,
    TangentSheep,
    deflection_to_action,
    kinematic_deflection,
    make_policy,
    scripted_dog_discrete,
    scripted_dog_fraction,
    tangent_deflection,
)
from dogsheep_marl.rules import observation, wrap

torch.set_num_threads(1)

P = GameParams()
HALF_PI = math.pi / 2


def obs_batch(states, p=P, backend="numpy"):
    """Observations of ``(rs, Δθ)`` pairs at ``t = 0``, as the env builds them."""
    rows = [observation(rs, d, 0, rs, p, SCALAR) for rs, d in states]
    batch = np.array(rows, np.float32)
    return torch.from_numpy(batch) if backend == "torch" else batch


def as_numpy(actions):
    return actions.numpy() if isinstance(actions, torch.Tensor) else actions


backends = pytest.mark.parametrize("backend", ["numpy", "torch"])


# -- the scripted dog ------------------------------------------------------------------------
@backends
def test_scripted_dog_continuous(backend):
    """Eq. 11: ``s = clip(R·Δθ/Vd, −1, 1) = clip(12.5·Δθ, −1, 1)``."""
    states = [(50.0, 0.04), (50.0, -0.02), (50.0, 0.0), (150.0, 0.5), (150.0, -3.0), (10.0, math.pi)]
    actions = ScriptedDog(P)(obs_batch(states, backend=backend))
    assert actions.shape == (6, 1)
    np.testing.assert_allclose(as_numpy(actions)[:, 0], [0.5, -0.25, 0.0, 1.0, -1.0, 1.0], atol=1e-6)
    if backend == "torch":
        assert actions.dtype == torch.float32
    else:
        assert actions.dtype == np.float32
    space = dogsheep_v0.parallel_env().action_space("dog_0")
    assert all(space.contains(a) for a in as_numpy(actions))


@backends
def test_scripted_dog_discrete(backend):
    """Stay while ``|Δθ| ≤ Vd/(2R) = 0.04``, else 1 (+) for ``Δθ > 0`` and 2 (−) for ``Δθ < 0``."""
    p = P.replace(dog_action="discrete")
    states = [(50.0, 0.03), (50.0, -0.039), (50.0, 0.0), (50.0, 0.05), (50.0, -0.05), (50.0, math.pi), (50.0, -3.1)]
    actions = ScriptedDog(p)(obs_batch(states, p, backend))
    assert as_numpy(actions).tolist() == [0, 0, 0, 1, 2, 1, 2]
    assert actions.dtype == (torch.int64 if backend == "torch" else np.int64)


def test_scripted_dog_rules_at_the_ties():
    """At exactly ``|Δθ| = Vd/(2R)`` staying and moving leave the same gap: stay.
    At ``Δθ = π`` both directions leave the same gap: +1 (continuous too)."""
    half = P.dog_speed / (2 * P.radius)
    assert scripted_dog_discrete(half, P, SCALAR) == 0
    assert scripted_dog_discrete(-half, P, SCALAR) == 0
    assert scripted_dog_discrete(math.nextafter(half, 1), P, SCALAR) == 1
    assert scripted_dog_discrete(math.nextafter(-half, -1), P, SCALAR) == 2
    assert scripted_dog_discrete(math.pi, P, SCALAR) == 1
    assert scripted_dog_fraction(math.pi, P, SCALAR) == 1.0
    assert scripted_dog_fraction(0.04, P, SCALAR) == 0.5


def test_discrete_dog_leaves_the_smallest_gap():
    """Away from ties, the discrete rule is the move among stay, +1, −1 that
    leaves the smallest ``|wrap(Δθ − s·Vd/R)|``."""
    step = P.dog_speed / P.radius
    dthetas = np.random.default_rng(0).uniform(-math.pi, math.pi, 2000)
    chosen = scripted_dog_discrete(dthetas, P, NUMPY)
    for d, action in zip(dthetas, chosen):
        gaps = [abs(wrap(d - s * step, SCALAR)) for s in (0.0, 1.0, -1.0)]
        if sorted(gaps)[1] - sorted(gaps)[0] > 1e-12:
            assert action == int(np.argmin(gaps))


# -- the sheep -------------------------------------------------------------------------------
SHEEP_SETS = [
    P.replace(sheep_action="continuous"),
    P.replace(sheep_action="discrete"),
    P.replace(sheep_action="discrete", n_deflections=7),
]


@backends
@pytest.mark.parametrize("p", SHEEP_SETS, ids=["continuous", "discrete181", "discrete7"])
def test_straight_sheep(p, backend):
    actions = as_numpy(StraightSheep(p)(obs_batch([(0.0, 1.0), (150.0, -2.0), (199.0, math.pi)], p, backend)))
    expected = [[0.0]] * 3 if p.sheep_action == "continuous" else [(p.n_deflections - 1) // 2] * 3
    assert actions.tolist() == expected


@pytest.mark.parametrize("policy", [StraightSheep, KinematicSheep])
@pytest.mark.parametrize("sheep_action", ["attenuated", "fixed"])
def test_policies_needing_straight_refuse_two_action_sets(policy, sheep_action):
    """Neither two-action set has ``δ = 0``, which these policies need."""
    with pytest.raises(ValueError, match=f"{policy.__name__}.*{sheep_action}"):
        policy(P.replace(sheep_action=sheep_action))
    with pytest.raises(ValueError, match=sheep_action):
        name = {StraightSheep: "straight", KinematicSheep: "kinematic"}[policy]
        make_policy(name, P.replace(sheep_action=sheep_action))


@pytest.mark.parametrize("policy", [StraightSheep, KinematicSheep])
def test_policies_needing_straight_refuse_an_even_discrete_set(policy):
    """``−π/2 + k·π/(K−1)`` is 0 for some k only when K is odd."""
    with pytest.raises(ValueError, match="n_deflections=180"):
        policy(P.replace(sheep_action="discrete", n_deflections=180))
    policy(P.replace(sheep_action="discrete", n_deflections=181))


@pytest.mark.parametrize("sheep_action", ["attenuated", "fixed", "discrete", "continuous"])
def test_tangent_and_random_work_with_every_sheep_action_set(sheep_action):
    p = P.replace(sheep_action=sheep_action)
    space = dogsheep_v0.parallel_env(sheep_action=sheep_action).action_space("sheep_0")
    batch = obs_batch([(50.0, 1.0), (150.0, -0.5), (0.0, 0.0)], p)
    for policy in (TangentSheep(p), RandomSheep(p, seed=0)):
        actions = policy(batch)
        assert len(actions) == 3 and all(space.contains(a) for a in actions)


def test_kinematic_rule():
    """Inside M0 (``rs < 100``) while ``(R − rs)/vs ≥ |Δθ|·R/Vd``, i.e. at
    ``rs = 50``: ``150/8 = 18.75 ≥ 12.5·|Δθ|``, ``|Δθ| ≤ 1.5``: tangential,
    away from the dog; beyond, or outside M0: straight."""
    rs = np.array([50.0, 50.0, 50.0, 50.0, 50.0, 99.9, 100.0, 150.0])
    d = np.array([0.5, -1.5, 0.0, math.nextafter(1.5, 2), -3.0, 0.1, 0.1, 0.1])
    expected = [HALF_PI, -HALF_PI, HALF_PI, 0.0, 0.0, HALF_PI, 0.0, 0.0]
    assert kinematic_deflection(rs, d, P, NUMPY).tolist() == expected
    assert [kinematic_deflection(r, x, P, SCALAR) for r, x in zip(rs.tolist(), d.tolist())] == expected


@backends
def test_kinematic_sheep(backend):
    p = P.replace(sheep_action="continuous")
    actions = as_numpy(KinematicSheep(p)(obs_batch([(50.0, 0.5), (50.0, -1.0), (50.0, 2.0), (120.0, 0.3)], p, backend)))
    assert actions[:, 0].tolist() == [1.0, -1.0, 0.0, 0.0]


def test_tangent_rule():
    """Inside ``r0 = 100`` tangential; outside along the tangent to the circle
    of radius ``r0``: ``δ = ±arcsin(r0/rs)``, ``π/3`` at ``rs = r0/sin(π/3)``."""
    rs = np.array([0.0, 99.0, 100.0, 100 / math.sin(math.pi / 3), 100 * math.sqrt(2), 150.0])
    d = np.array([0.0, -2.0, 1.0, 0.2, -0.2, 0.0])
    expected = [HALF_PI, -HALF_PI, HALF_PI, math.pi / 3, -math.pi / 4, math.asin(100 / 150)]
    np.testing.assert_allclose(tangent_deflection(rs, d, P, NUMPY), expected, rtol=1e-12)
    scalars = [tangent_deflection(r, x, P, SCALAR) for r, x in zip(rs.tolist(), d.tolist())]
    np.testing.assert_allclose(scalars, expected, rtol=1e-12)


@backends
def test_tangent_sheep(backend):
    p = P.replace(sheep_action="continuous")
    actions = as_numpy(TangentSheep(p)(obs_batch([(30.0, -0.5), (100 * math.sqrt(2), 2.0)], p, backend)))
    np.testing.assert_allclose(actions[:, 0], [-1.0, 0.5], atol=1e-6)


def test_tangent_sheep_spirals_out_to_r0():
    """Running tangentially from the centre, ``rs² = n·vs²`` after ``n`` steps:
    it first reaches ``r0 = 100`` after ``(R/Vd)² = 156.25``, i.e. 157 steps."""
    env = dogsheep_v0.parallel_env(sheep_action="continuous", max_cycles=400)
    obs, _ = env.reset(options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": math.pi})
    sheep = TangentSheep(env.params)
    radii = []
    while env.rs < env.params.r0:
        obs, *_ = env.step({"dog_0": 0.0, "sheep_0": sheep(obs["sheep_0"][None])[0]})
        radii.append(env.rs)
    assert len(radii) == 157
    np.testing.assert_allclose(np.square(radii), 64.0 * np.arange(1, 158), rtol=1e-9)


@backends
def test_random_sheep(backend):
    """``δ ~ U[−π/2, π/2]`` every step, from the policy's own seeded generator."""
    p = P.replace(sheep_action="continuous")
    batch = obs_batch([(50.0, 0.5)] * 4000, p, backend)
    a = as_numpy(RandomSheep(p, seed=3)(batch))[:, 0]
    assert a.min() >= -1.0 and a.max() <= 1.0 and a.min() < -0.99 and a.max() > 0.99
    counts, _ = np.histogram(a, bins=10, range=(-1, 1))
    assert counts.min() > 330 and counts.max() < 470  # 400 expected per bin
    assert np.array_equal(a, as_numpy(RandomSheep(p, seed=3)(batch))[:, 0])
    assert not np.array_equal(a, as_numpy(RandomSheep(p, seed=4)(batch))[:, 0])
    sheep = RandomSheep(p, seed=3)
    first, second = as_numpy(sheep(batch[:10])), as_numpy(sheep(batch[:10]))
    assert not np.array_equal(first, second)  # a new draw each step
    sheep.seed(3)
    assert np.array_equal(as_numpy(sheep(batch[:10])), first)


def test_numpy_and_torch_agree():
    p = P.replace(sheep_action="discrete", dog_action="discrete")
    rng = np.random.default_rng(1)
    states = list(zip(rng.uniform(0, 200, 500), rng.uniform(-math.pi, math.pi, 500)))
    for make in (ScriptedDog, StraightSheep, KinematicSheep, TangentSheep):
        policy = make(p)
        np.testing.assert_array_equal(policy(obs_batch(states, p)), policy(obs_batch(states, p, "torch")).numpy())


# -- deflection_to_action --------------------------------------------------------------------
DELTAS = np.concatenate([np.linspace(-HALF_PI, HALF_PI, 721), np.random.default_rng(2).uniform(-HALF_PI, HALF_PI, 500)])


def test_deflection_to_continuous_is_exact():
    p = P.replace(sheep_action="continuous")
    actions = deflection_to_action(DELTAS, DELTAS * 0, DELTAS * 0, p, NUMPY)
    assert actions.shape == (len(DELTAS), 1) and actions.dtype == np.float32
    np.testing.assert_allclose(actions[:, 0] * HALF_PI, DELTAS, atol=1e-6)


@pytest.mark.parametrize("k", [2, 3, 4, 7, 181])
def test_deflection_to_discrete_is_nearest(k):
    p = P.replace(sheep_action="discrete", n_deflections=k)
    table = -HALF_PI + np.arange(k) * (math.pi / (k - 1))
    actions = deflection_to_action(DELTAS, DELTAS * 0, DELTAS * 0, p, NUMPY)
    assert actions.dtype == np.int64 and actions.min() >= 0 and actions.max() < k
    gaps = np.abs(table[None, :] - DELTAS[:, None])
    chosen = gaps[np.arange(len(DELTAS)), actions]
    np.testing.assert_allclose(chosen, gaps.min(axis=1), atol=1e-12)


@pytest.mark.parametrize("sheep_action", ["attenuated", "fixed"])
def test_deflection_to_two_action_sets_is_the_nearer(sheep_action):
    """Two deflections ``±θ``: the positive one (action 1) is nearer for ``δ > 0``."""
    p = P.replace(sheep_action=sheep_action)
    delta = np.array([-1.0, -1e-9, 1e-9, 0.3, HALF_PI])
    actions = deflection_to_action(delta, np.full(5, 50.0), np.full(5, 1.0), p, NUMPY)
    assert actions.tolist() == [0, 0, 1, 1, 1]


def test_deflection_to_action_on_torch():
    p = P.replace(sheep_action="discrete")
    delta = torch.tensor([-HALF_PI, 0.0, 0.3, HALF_PI], dtype=torch.float64)
    from dogsheep_marl.ops import torch_ops

    actions = deflection_to_action(delta, delta * 0, delta * 0, p, torch_ops())
    assert actions.dtype == torch.int64
    assert actions.tolist() == [0, 90, round(90 + 0.3 / (math.pi / 180)), 180]


# -- by name ---------------------------------------------------------------------------------
def test_make_policy_by_name():
    assert set(SHEEP_POLICIES) == {"straight", "random", "kinematic", "tangent", "away"}
    assert set(DOG_POLICIES) == {"scripted"}
    p = P.replace(sheep_action="continuous")
    for name, cls in {**SHEEP_POLICIES, **DOG_POLICIES}.items():
        policy = make_policy(name, p)
        assert type(policy) is cls and policy.params == p
    assert make_policy("scripted").params == GameParams()
    with pytest.raises(ValueError, match="'wolf'"):
        make_policy("wolf", p)


def test_policies_play_the_env():
    """Every named policy drives the env through a whole episode."""
    for sheep_action in ("continuous", "discrete"):
        env = dogsheep_v0.parallel_env(sheep_action=sheep_action, dog_action="discrete")
        dog = make_policy("scripted", env.params)
        for name in SHEEP_POLICIES:
            sheep = make_policy(name, env.params)
            obs, _ = env.reset(seed=0)
            while env.agents:
                obs, *_ = env.step({"dog_0": dog(obs["dog_0"][None])[0], "sheep_0": sheep(obs["sheep_0"][None])[0]})
            assert env.last_outcome in (1, 2, 3)
