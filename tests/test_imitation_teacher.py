"""What imitation learns from (dogsheep_marl.training.imitation_teacher) and the network it may
fit (models.FourierFeatures): the deadbeat hold puts the dog at the sheep's antipode in one
step wherever a deflection can, the hold teacher is the oracle outside ``r0``, the knife
weights fall exactly on the knife-edge states, a weighted loss counts a state as often as its
weight, and a Fourier-fed network survives its checkpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dogsheep_marl import rules
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import scripted_dog_fraction
from dogsheep_marl.training import imitation, models
from dogsheep_marl.training.checkpoint import CheckpointError, load_policy, policy_from_checkpoint, save_checkpoint
from dogsheep_marl.training.imitation_teacher import KNIFE, DeadbeatHold, hold_teacher, knife_weights

GAME = GameParams(speed_ratio=4.5, sheep_action="continuous")
SOLVED = GameParams(sheep_action="continuous", speed_ratio=2.0, timeout_reward=True)  # test_imitation's, solved once


def test_the_deadbeat_hold_puts_the_dog_at_the_antipode_in_one_step():
    """Inside ``r0``, wherever the hold's deflection is short of a full turn, one step of the
    rules (the sheep's move, eq. 11's dog) leaves ``|Δθ| = π`` exactly; where it turns fully
    it still gains on the antipode (break: dropping ``ω`` from ``φ* = ε + ω``, or turning
    towards the dog, fails it)."""
    p = GAME
    rs, eps, side = (a.ravel() for a in np.meshgrid(np.linspace(0.05, 0.97, 24) * p.r0, np.linspace(0, 0.03, 13),
                                                  [-1.0, 1.0]))
    dtheta = rules.wrap(side * (math.pi - eps), NUMPY)
    delta = DeadbeatHold(p).deflection(rs, dtheta, NUMPY)
    _, theta_s = rules.move_sheep(rs, np.zeros_like(rs), delta, p, NUMPY)
    theta_d = rules.move_dog(-dtheta, scripted_dog_fraction(dtheta, p, NUMPY), p, NUMPY)
    after = np.abs(rules.relative_angle(theta_s, theta_d, NUMPY))
    short = np.abs(delta) < math.pi / 2
    assert short.sum() > 100 and (~short).sum() > 10
    np.testing.assert_allclose(after[short], math.pi, atol=1e-12)
    assert (after[~short] > np.abs(dtheta[~short])).all()


def test_the_hold_teacher_is_the_oracle_outside_r0_and_the_hold_inside():
    """Beyond ``r0`` and short of ``shift_from`` the hold teacher's action is the oracle's, beyond
    it it is moved ``shift`` towards the radial, inside ``r0`` it is the deadbeat hold's."""
    p, shift, start = SOLVED, 0.005, 150.0
    oracle = solve(p).policy()
    taught = hold_teacher(p, oracle, shift, start)
    rng = np.random.default_rng(0)
    radii = np.concatenate([rng.uniform(1, p.r0 - 1, 200), rng.uniform(p.r0 + 1, start - 1, 200),
                            rng.uniform(start + 1, p.radius - 1, 200)])
    dtheta = rng.uniform(-math.pi, math.pi, radii.size)
    obs = np.stack(rules.observation(radii, dtheta, np.zeros_like(radii), radii, p, NUMPY), -1).astype(np.float32)
    got, want = taught(obs)[:, 0], np.asarray(oracle(obs))[:, 0]
    inside, middle, far = radii < p.r0, (radii > p.r0) & (radii < start), radii > start
    np.testing.assert_allclose(got[inside], DeadbeatHold(p)(obs[inside])[:, 0], atol=1e-6)
    np.testing.assert_array_equal(got[middle], want[middle])
    np.testing.assert_allclose(got[far], np.clip(want[far] - shift * np.sign(want[far]), -1, 1), atol=1e-6)


def test_knife_weights_fall_on_the_oracles_knife_edge_states():
    """``1 + w`` exactly where the oracle's margin is in ``(0, KNIFE]``, 1 elsewhere; w = 0 is all ones."""
    solution = solve(SOLVED)
    rng = np.random.default_rng(1)
    radii, dtheta = rng.uniform(0, SOLVED.radius, 20_000), rng.uniform(-math.pi, math.pi, 20_000)
    obs = torch.as_tensor(np.stack(rules.observation(radii, dtheta, 0 * radii, radii, SOLVED, NUMPY), -1),
                          dtype=torch.float32)
    o = obs.double().numpy()
    margin = solution.value(o[:, 0] * SOLVED.radius, np.arctan2(o[:, 1], o[:, 2]))
    knife = (margin > 0) & (margin <= KNIFE)
    assert knife.any() and (~knife).any()
    w = knife_weights(solution, SOLVED, obs, 20.0).numpy()
    np.testing.assert_array_equal(w, np.where(knife, 21.0, 1.0))
    assert (knife_weights(solution, SOLVED, obs, 0.0) == 1).all()


@pytest.mark.parametrize("sheep_action", ["attenuated", "continuous"])
def test_a_weighted_loss_counts_a_state_as_often_as_its_weight(sheep_action):
    """Weight 2 on a state is that state twice in the batch, weights 1 are the plain mean
    (break: normalising by the batch size instead of the weights fails it)."""
    params = GAME.replace(sheep_action=sheep_action)
    arch = imitation.network_architecture(params, hidden=[8])
    torch.manual_seed(0)
    net = models.policy_network(arch)
    obs = torch.rand(6, rules.N_OBS)
    labels = torch.tensor([0, 1, 1, 0, 1, 0]) if sheep_action == "attenuated" else torch.rand(6, 1) * 2 - 1
    weights = torch.tensor([1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    twice = torch.cat([obs, obs[1:2]]), torch.cat([labels, labels[1:2]])
    torch.testing.assert_close(imitation.loss_of(arch, net, obs, labels, weights), imitation.loss_of(arch, net, *twice))
    torch.testing.assert_close(imitation.loss_of(arch, net, obs, labels, torch.ones(6)),
                               imitation.loss_of(arch, net, obs, labels))


def _fourier_checkpoint(path, fourier):
    arch = imitation.network_architecture(GAME, hidden=[16], features="relative", fourier=fourier)
    torch.manual_seed(3)
    net = models.policy_network(arch).eval()
    save_checkpoint(str(path), {"group": "sheep", "model": "imitation_dagger", "params": GAME.as_dict(), "config": {},
                                "policy": {"architecture": arch, "state_dict": net.state_dict()}})
    return arch, net


def test_a_fourier_network_keeps_its_features_through_the_checkpoint(tmp_path):
    """The Fourier matrix ``B`` is in the state dict, so the loaded network acts as the saved
    one although a rebuilt network draws another ``B`` (break: a ``B`` that is not a buffer,
    or rebuilt without ``fourier``, fails it); it reads only the relative columns."""
    arch, net = _fourier_checkpoint(tmp_path / "f.pt", [8, 2.0])
    assert arch["fourier"] == [8, 2.0] and arch["features"] == [0, 1, 2, 3]
    assert "1.0.b" in net.state_dict() and not any(n.endswith(".b") for n, _ in net.named_parameters())
    torch.manual_seed(99)
    policy = load_policy(str(tmp_path / "f.pt"))
    obs = torch.rand(50, rules.N_OBS)
    torch.testing.assert_close(policy(obs), net(obs))
    other = obs.clone()
    other[:, 4:] = torch.rand(50, rules.N_OBS - 4)
    torch.testing.assert_close(policy(other), policy(obs))
    rebuilt = models.policy_network(arch)
    assert not torch.equal(rebuilt.state_dict()["1.0.b"], net.state_dict()["1.0.b"])


@pytest.mark.parametrize("fourier", [[0, 2.0], [8, 0.0], [8, float("inf")], [8.5, 1.0], [8], "8,2"])
def test_a_checkpoint_with_a_bad_fourier_is_refused(tmp_path, fourier):
    _fourier_checkpoint(tmp_path / "f.pt", [8, 2.0])
    ckpt = torch.load(tmp_path / "f.pt", weights_only=False)
    ckpt["policy"]["architecture"]["fourier"] = fourier
    with pytest.raises(CheckpointError, match="invalid fourier"):
        policy_from_checkpoint(ckpt, "f.pt")
