"""The batched env's TensorDict layout: ``PettingZooWrapper``'s keys, specs and tensordicts for ``N`` games.

What :class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` shows of its games
and reads from its callers, apart from the games themselves: the groups
(:data:`GROUP_MAP`, ``dog`` and ``sheep`` of one agent each) and their entries'
keys, the specs of one game as ``PettingZooWrapper`` lays them out
(:func:`unbatched_specs`), the actions read from a step's tensordict and checked
against their space (:func:`read_action`), and the tensordicts the env returns
(:func:`game_outputs` after a reset or a step, :func:`restarted_rows` when
``maybe_reset`` restarts some games), whose observations and global states are
float32 columns (:func:`float32_columns`). What the rules make the same for both
agents (the observation, the info entries, the done flags) is one tensor in both
groups: copies would cost a tenth of a step at large ``N``.
"""

from __future__ import annotations

import torch
from gymnasium.spaces import Discrete
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded

from .. import rules
from ..actions import dog_action_space, sheep_action_space
from ..compat import new_tensordict
from ..params import GameParams
from ..rules import Outcome
from .dogsheep import DOG, SHEEP

GROUP_MAP = {"dog": [DOG], "sheep": [SHEEP]}
"""The groups, as ``PettingZooWrapper`` forms them from the agent names ``dog_0``, ``sheep_0``."""
GROUPS = tuple(GROUP_MAP)
INFO_KEYS = ("outcome", "t", "birth_region")
DONE_KEYS = ("done", "terminated", "truncated")


# -- the specs ----------------------------------------------------------------------------------
def action_sizes(p: GameParams) -> dict[str, int | None]:
    """Per group, the number of discrete actions, or ``None`` where the action is continuous."""
    spaces = {"dog": dog_action_space(p), "sheep": sheep_action_space(p)}
    return {g: int(s.n) if isinstance(s, Discrete) else None for g, s in spaces.items()}


def _action_spec(n: int | None, categorical: bool):
    """One agent's action spec, as ``PettingZooWrapper`` converts the Gymnasium space."""
    if n is None:
        return Bounded(low=-1.0, high=1.0, shape=(1, 1), dtype=torch.float32)
    if categorical:
        return Categorical(n, shape=(1,), dtype=torch.int64)
    return OneHot(n, shape=(1, n), dtype=torch.int64)


def _bounded(bounds, shape) -> Bounded:
    low, high = (torch.tensor(b, dtype=torch.float32).expand(shape).clone() for b in bounds)
    return Bounded(low=low, high=high, shape=shape, dtype=torch.float32)


def unbatched_specs(
    p: GameParams, categorical_actions: bool = True, return_state: bool = False
) -> dict[str, Composite]:
    """The specs of one game, laid out as ``PettingZooWrapper`` lays them out
    (``batch_size=[]``): ``{"full_observation_spec", "full_action_spec",
    "full_reward_spec", "full_done_spec"}``."""
    flag = lambda shape: Categorical(2, shape=shape, dtype=torch.bool)  # noqa: E731
    obs = _bounded(rules.observation_bounds(p), (1, rules.N_OBS))
    info = Composite({k: Unbounded(shape=(1,), dtype=torch.float32) for k in INFO_KEYS}, shape=(1,))
    observation = Composite({g: Composite(observation=obs.clone(), info=info.clone(), shape=(1,)) for g in GROUPS})
    if return_state:
        observation["state"] = _bounded(rules.state_bounds(p), (rules.N_STATE,))
    sizes = action_sizes(p)
    action = Composite(
        {g: Composite(action=_action_spec(sizes[g], categorical_actions), shape=(1,)) for g in GROUPS}
    )
    reward = Composite({g: Composite(reward=Unbounded(shape=(1, 1), dtype=torch.float32), shape=(1,)) for g in GROUPS})
    done = Composite({k: flag((1,)) for k in DONE_KEYS})
    for g in GROUPS:
        done[g] = Composite({k: flag((1, 1)) for k in DONE_KEYS}, shape=(1,))
    return {
        "full_observation_spec": observation,
        "full_action_spec": action,
        "full_reward_spec": reward,
        "full_done_spec": done,
    }


def widest(specs):
    """The spec whose bounded entries span all of ``specs``' bounds (same keys and shapes)."""
    out = specs[0].clone()
    for key, spec in out.items(True, True):
        if isinstance(spec, Bounded):
            low = torch.stack([s[key].space.low for s in specs]).amin(0)
            high = torch.stack([s[key].space.high for s in specs]).amax(0)
            out[key] = Bounded(low=low, high=high, shape=spec.shape, dtype=spec.dtype)
    return out


# -- the actions --------------------------------------------------------------------------------
def read_action(tensordict, group: str, n: int | None, categorical: bool, num_envs: int, dtype: torch.dtype):
    """A group's actions as a ``[N]`` tensor of ``dtype``, after checking them against
    their space (``n`` discrete actions, as integers if ``categorical`` else one-hot;
    ``None``: floats in [-1, 1]); one outside it raises ``ValueError`` naming the group."""
    action = tensordict.get((group, "action"), None)
    N = num_envs
    if n is None:
        space, shape = "floats in [-1, 1]", (N, 1, 1)
    elif categorical:
        space, shape = f"integers in [0, {n - 1}]", (N, 1)
    else:
        space, shape = f"one-hot integer vectors of length {n}", (N, 1, n)
    expected = f"expected {space} of shape {shape}"
    if action is None:
        raise ValueError(f"missing action for group {group!r}: {expected}")
    if tuple(action.shape) != shape:
        raise ValueError(f"invalid action for group {group!r}: shape {tuple(action.shape)}, {expected}")
    integral = not (action.is_floating_point() or action.is_complex() or action.dtype == torch.bool)
    if (n is None) == integral:
        raise ValueError(f"invalid action for group {group!r}: dtype {action.dtype}, {expected}")
    low, high = (-1.0, 1.0) if n is None else (0, n - 1 if categorical else 1)
    # One pass over the batch for the common, valid case; NaN fails both tests.
    least, most = torch.aminmax(action)
    valid = bool(least >= low) and bool(most <= high)
    if valid and n is not None and not categorical:
        valid = bool((action.sum(-1) == 1).all())
    if not valid:
        bad = ~((action >= low) & (action <= high))
        if n is not None and not categorical:
            bad = bad | (action.sum(-1, keepdim=True) != 1)
        game = int(bad.reshape(N, -1).any(-1).nonzero()[0])
        raise ValueError(f"invalid action for group {group!r} in game {game}: {action[game].tolist()}; {expected}")
    if n is not None and not categorical:
        action = action.argmax(-1)
    return action.reshape(N).to(dtype)


# -- the outputs --------------------------------------------------------------------------------
def game_outputs(code, obs, info, state, sheep_reward, batch_size: torch.Size, device) -> TensorDict:
    """The tensordict of every game: the done flags from the outcome codes ``code``
    (``[N]``), the observations ``obs`` (``[N, 7]``), the ``info`` entries (``[N]``
    each), the global state if given (``[N, 8]``), and the rewards of a step if
    ``sheep_reward`` is given (``[N]``; the dog's are their negatives)."""
    N = batch_size[0]
    done = code != int(Outcome.RUNNING)
    truncated = code == int(Outcome.TRUNCATED)
    flags = {"done": done, "terminated": done & ~truncated, "truncated": truncated}
    per_agent = torch.Size((N, 1))
    out = {k: v.unsqueeze(-1) for k, v in flags.items()}
    if sheep_reward is not None:
        sheep = sheep_reward.to(torch.float32).reshape(N, 1, 1)
        rewards = {"dog": -sheep, "sheep": sheep}
    # What is the same for both agents is one tensor in both groups (see the module docstring).
    shared = {k: v.reshape(N, 1, 1).clone() for k, v in flags.items()}
    shared["observation"] = obs.unsqueeze(1)
    info = {k: v.unsqueeze(-1) for k, v in info.items()}
    for g in GROUPS:
        group = dict(shared)
        group["info"] = new_tensordict(info, per_agent, device)
        if sheep_reward is not None:
            group["reward"] = rewards[g]
        out[g] = new_tensordict(group, per_agent, device)
    if state is not None:
        out["state"] = state
    # Every entry is built here with the spec's shapes, so the validation a
    # public constructor does (a tenth of a step at small N) is skipped.
    return new_tensordict(out, batch_size, device)


def restarted_rows(tensordict, index, obs, fresh_info, state, device):
    """``tensordict`` (a step's output) with the games ``index``, which had ended and
    have been restarted, given their new observations ``obs``, ``info`` entries
    ``fresh_info`` and global state ``state`` (``None`` unless returned): the rows
    and entries that a restart changes are rewritten, the rest kept."""
    # Every ended game restarts, so no game is done any more and every outcome
    # is 0. The groups are rebuilt, keeping what else they hold (the actions,
    # a policy's outputs), rather than set entry by entry, which validates
    # each entry and costs more than the restart itself at small N. As in
    # game_outputs, the groups share what is the same for both agents.
    running = torch.zeros_like(tensordict.get("done"))
    for key in DONE_KEYS:
        tensordict.set(key, running.clone())
    first = tensordict.get(GROUPS[0])
    shared = {key: running.unsqueeze(-1).clone() for key in DONE_KEYS}
    shared["observation"] = _with_rows(first.get("observation"), index, obs.unsqueeze(1))
    first_info = first.get("info")
    restarted_info = {"outcome": torch.zeros_like(first_info.get("outcome"))}
    for key in ("t", "birth_region"):
        restarted_info[key] = _with_rows(first_info.get(key), index, fresh_info[key].unsqueeze(-1))
    for g in GROUPS:
        group = tensordict.get(g)
        entries = dict(group.items())
        entries.update(shared)
        info = dict(entries["info"].items())
        info.update(restarted_info)
        entries["info"] = new_tensordict(info, group.batch_size, device)
        tensordict.set(g, new_tensordict(entries, group.batch_size, device))
    if state is not None:
        tensordict.set("state", _with_rows(tensordict.get("state"), index, state))
    return tensordict


def _with_rows(values, index, rows):
    """A copy of ``values`` with the rows ``index`` replaced by ``rows``."""
    values = values.clone()
    values[index] = rows
    return values


def float32_columns(columns):
    """``[M, K]`` float32 from K columns of shape ``[M]``: columns of one shape and dtype
    stacked, then converted (one conversion per element, as a column's write does: the
    same numbers; about a third of the time of K strided writes at ``M = 1`` with
    PyTorch 2.13), others written one column at a time (broadcasting)."""
    first = columns[0]
    if all(isinstance(c, torch.Tensor) and c.shape == first.shape and c.dtype == first.dtype for c in columns) \
            and first.dim() == 1:
        return torch.stack(columns, -1).to(torch.float32)
    out = torch.empty((first.shape[0], len(columns)), dtype=torch.float32, device=first.device)
    for j, column in enumerate(columns):
        out[:, j] = column
    return out
