"""The canonical evaluation: any sheep against any dog, many episodes at once.

Protocol (versioned by :data:`PROTOCOL_VERSION`, recorded in every result):

* Start states are the first ``n`` of a fixed list drawn from
  ``numpy.random.default_rng(seed)`` as ``rng.random((n, 3))`` (rows ``u_r, u_θs,
  u_θd``, mapped by :func:`dogsheep_marl.rules.start_from_uniforms`), so every
  policy compared meets the same starts and a smaller evaluation is a prefix of a
  larger one.
* A stochastic policy draws from its own generator, seeded with ``seed + 1``
  before the run (policies with a ``seed(int)`` method), never from the starts'.
* Episodes are played all at once, by the rules of :mod:`dogsheep_marl.rules`:
  on NumPy arrays (``backend="numpy"``, the default: the episodes still running
  are compacted every step) or in the batched TorchRL env
  (``backend="batched"``, :class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv`,
  whose policies get torch tensors). Differential tests prove both identical to
  the PettingZoo env. The batched env steps every game until the last one ends
  (the ended ones held by the ``_step`` mask), so there a policy is asked for all
  ``N`` actions each step: a stochastic policy then consumes its stream
  differently, and the result is a different sample of the same distribution.
  On this CPU the NumPy backend was 2-5× faster at N = 100,000.
"""

from __future__ import annotations

import math

import numpy as np

from . import rules
from .ops import NUMPY
from .params import GameParams
from .rules import Outcome, Region

PROTOCOL_VERSION = "1"
Z95 = 1.959963984540054


def start_states(n: int, params: GameParams, seed: int = 0):
    """The protocol's first ``n`` start states ``(rs, θs, θd)`` as float64 arrays."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"invalid n_episodes={n!r}: must be an integer >= 1")
    u = np.random.default_rng(seed).random((int(n), 3))
    return rules.start_from_uniforms(u[:, 0], u[:, 1], u[:, 2], params, NUMPY)


def first_observations(starts, params: GameParams) -> np.ndarray:
    """The observations ``(N, 7)`` (float32, as the env gives them) at start states ``(rs, θs, θd)``."""
    rs, ts, td = (np.asarray(x, np.float64) for x in starts)
    obs = rules.observation(rs, rules.relative_angle(ts, td, NUMPY), np.zeros(rs.shape, np.int64), rs, params, NUMPY)
    return np.stack(obs, axis=-1).astype(np.float32)


def _as_numbers(agent: str, actions, n: int, continuous: bool, n_discrete: int):
    """A policy's batch of actions as float64 numbers, refusing invalid ones."""
    a = np.asarray(actions)
    if continuous:
        if a.shape not in ((n,), (n, 1)) or a.dtype.kind != "f":
            raise ValueError(f"{agent} policy returned actions of shape {a.shape}, dtype {a.dtype}; expected floats of shape ({n}, 1)")
        a = a.reshape(n).astype(np.float64)
        if not np.all((a >= -1.0) & (a <= 1.0)):
            raise ValueError(f"{agent} policy returned actions outside [-1, 1] or not finite")
        return a
    if a.shape != (n,) or a.dtype.kind not in "iu":
        raise ValueError(f"{agent} policy returned actions of shape {a.shape}, dtype {a.dtype}; expected integers of shape ({n},)")
    if not np.all((a >= 0) & (a < n_discrete)):
        raise ValueError(f"{agent} policy returned actions outside [0, {n_discrete - 1}]")
    return a.astype(np.float64)


BACKENDS = ("numpy", "batched")


def play(sheep, dog, params: GameParams, starts, backend: str = "numpy"):
    """Play one episode from each start ``(rs, θs, θd)``, all at once.

    ``sheep`` and ``dog`` are policies: observation batch ``(N, 7)`` →
    action batch. ``backend`` is one of :data:`BACKENDS`. Returns a dict of
    NumPy arrays: ``outcome`` (:class:`Outcome` codes), ``length`` (steps),
    ``sheep_return``, ``birth_region``.
    """
    if backend == "batched":
        return _play_batched(sheep, dog, params, starts)
    if backend != "numpy":
        raise ValueError(f"invalid backend={backend!r}: must be one of {list(BACKENDS)}")
    p = params
    rs, ts, td = (np.array(x, np.float64) for x in starts)
    n = rs.shape[0]
    r_birth = rs.copy()
    t = np.zeros(n, np.int64)
    birth = rules.region(rs, rules.relative_angle(ts, td, NUMPY), p, NUMPY).astype(np.int64)
    code_out = np.zeros(n, np.int64)
    length = np.zeros(n, np.int64)
    ret = np.zeros(n, np.float64)
    idx = np.arange(n)  # the episodes still running, compacted every step
    sheep_cont = p.sheep_action == "continuous"
    n_sheep = p.n_deflections if p.sheep_action == "discrete" else 2
    dog_cont = p.dog_action == "continuous"
    while idx.size:
        dtheta = rules.relative_angle(ts, td, NUMPY)
        obs = np.stack(rules.observation(rs, dtheta, t, r_birth, p, NUMPY), axis=-1).astype(np.float32)
        a = _as_numbers("sheep", sheep(obs), idx.size, sheep_cont, n_sheep)
        s = _as_numbers("dog", dog(obs), idx.size, dog_cont, 3)
        delta = rules.sheep_deflection(a, rs, dtheta, p, NUMPY)
        frac = rules.dog_arc_fraction(s, p, NUMPY)
        rs, ts, td, t, code, reward = rules.step(rs, ts, td, t, r_birth, delta, frac, p, NUMPY)
        ret[idx] += reward
        done = code != Outcome.RUNNING
        if done.any():
            code_out[idx[done]] = code[done]
            length[idx[done]] = t[done]
            keep = ~done
            idx, rs, ts, td, t, r_birth = idx[keep], rs[keep], ts[keep], td[keep], t[keep], r_birth[keep]
    return {"outcome": code_out, "length": length, "sheep_return": ret, "birth_region": birth}


def _play_batched(sheep, dog, params: GameParams, starts):
    """:func:`play` in the batched TorchRL env, its ``_step`` mask holding the
    games that have ended."""
    import torch
    from tensordict import TensorDict

    from .envs.batched import BatchedDogSheepEnv

    n = len(starts[0])
    env = BatchedDogSheepEnv(n, **params.as_dict())
    keys = ("sheep_r", "sheep_theta", "dog_theta")
    out = env.reset(options={k: torch.as_tensor(np.asarray(v, np.float64)) for k, v in zip(keys, starts)})
    birth = out["sheep", "info", "birth_region"].reshape(n).long()
    sheep_return = torch.zeros(n, dtype=torch.float64)
    running = torch.ones(n, dtype=torch.bool)
    shapes = {"sheep": env.full_action_spec["sheep", "action"].shape, "dog": env.full_action_spec["dog", "action"].shape}
    while running.any():
        obs = out["sheep", "observation"].reshape(n, rules.N_OBS)
        actions = {
            group: torch.as_tensor(np.asarray(a) if not isinstance(a, torch.Tensor) else a).reshape(shapes[group])
            for group, a in (("sheep", sheep(obs)), ("dog", dog(obs)))
        }
        step_in = TensorDict({g: {"action": a} for g, a in actions.items()}, batch_size=[n])
        step_in["_step"] = running.clone()
        out = env.step(step_in)["next"]
        sheep_return += out["sheep", "reward"].reshape(n).double() * running
        running = ~out["done"].reshape(n)
    return {
        "outcome": env.last_outcome.numpy().astype(np.int64),
        "length": env.t.numpy().astype(np.int64),
        "sheep_return": sheep_return.numpy(),
        "birth_region": birth.numpy(),
    }


def wilson_interval(successes: int, n: int, z: float = Z95):
    """The Wilson score interval of a binomial proportion (95% by default)."""
    if n <= 0:
        return (math.nan, math.nan)
    phat = successes / n
    denom = 1 + z * z / n
    centre = (phat + z * z / (2 * n)) / denom
    half = z * math.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(episodes: dict) -> dict:
    """Escape rate with its 95% Wilson interval, mean return and length, the
    other outcomes' rates, and the escape rate by birth region."""
    outcome = episodes["outcome"]
    n = int(outcome.size)
    escapes = int(np.sum(outcome == Outcome.ESCAPED))
    lo, hi = wilson_interval(escapes, n)
    by_region = {}
    for reg in Region:
        mask = episodes["birth_region"] == reg
        k = int(mask.sum())
        by_region[reg.name] = {
            "episodes": k,
            "escape_rate": float(np.mean(outcome[mask] == Outcome.ESCAPED)) if k else None,
        }
    return {
        "episodes": n,
        "escape_rate": escapes / n,
        "ci_low": lo,
        "ci_high": hi,
        "capture_rate": float(np.mean(outcome == Outcome.CAPTURED)),
        "truncation_rate": float(np.mean(outcome == Outcome.TRUNCATED)),
        "mean_return": float(np.mean(episodes["sheep_return"])),
        "mean_length": float(np.mean(episodes["length"])),
        "by_birth_region": by_region,
    }


def evaluate(sheep, dog, params: GameParams, n_episodes: int = 10_000, seed: int = 0, backend: str = "numpy") -> dict:
    """Play the protocol's first ``n_episodes`` starts and summarise them."""
    starts = start_states(n_episodes, params, seed)
    for policy in (sheep, dog):
        if hasattr(policy, "seed"):
            policy.seed(seed + 1)
    result = summarize(play(sheep, dog, params, starts, backend))
    result["protocol_version"] = PROTOCOL_VERSION
    result["seed"] = seed
    return result
