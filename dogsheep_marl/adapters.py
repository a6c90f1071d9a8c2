"""Bring your own learner: grade any sheep policy with one call.

    from dogsheep_marl import grade
    g = grade(model, speed_ratio=2.0, sheep_action="attenuated")
    print(g["escape_rate"], g["fraction_of_oracle"])

:func:`grade` turns ``policy`` into a project policy (:func:`as_sheep_policy`)
and hands it to :func:`dogsheep_marl.grading.grade`, whose docstring documents
every field of the dict it returns. Accepted policies:

* a project policy (a :class:`dogsheep_marl.policies.Policy` subclass: the
  named sheep, the oracle's sheep, a learned sheep), which must be a sheep
  made for the same game;
* a TorchRL / tensordict module (:class:`tensordict.nn.TensorDictModuleBase`):
  it gets a TensorDict with the observations under its first ``in_key`` and
  the action is read from its ``"action"`` out_key, else its first one, under
  ``tensordict.nn.set_interaction_type(DETERMINISTIC)`` and ``torch.no_grad()``;
* a Stable-Baselines3 model, or anything with ``predict(obs,
  deterministic=True)`` returning ``(actions, state)``;
* any callable from an observation batch ``(N, 7)`` float32 NumPy array to an
  action batch.

Actions are normalised to what the action set expects: torch tensors to NumPy;
``sheep_action="continuous"``: floats in [−1, 1] of shape ``(N,)`` or
``(N, 1)``, given as ``(N, 1)``; the discrete sets (``"attenuated"``,
``"fixed"``: 2 actions; ``"discrete"``: ``n_deflections``): integers (not
bools) of shape ``(N,)`` or ``(N, 1)``, or one-hot rows ``(N, k)``, given as
int64 ``(N,)``. The policy is probed once on a small batch before the long
run, so a policy that cannot read the observations, or returns actions of the
wrong shape, dtype or range, fails at once with a :class:`ValueError` saying
what was expected and what came back.

Nothing here imports torch, tensordict or stable_baselines3 unless the object
given needs it (:func:`sb3_vec_env` is the one place that imports
stable_baselines3, when it is called).
"""

from __future__ import annotations

import sys

import numpy as np

from . import evaluation, grading
from .actions import sheep_action_space
from .params import PARAM_NAMES, GameParams
from .policies import Policy

PROBE_EPISODES = 8  # the small batch a policy is tried on before the long run
OBSERVATION_ROWS = "[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]"


def game_params(**game_parameters) -> GameParams:
    """The game of ``game_parameters`` (``GameParams``' keywords), unknown names refused."""
    unknown = sorted(set(game_parameters) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"unknown game parameter(s) {unknown}; allowed: {sorted(PARAM_NAMES)}")
    return GameParams(**game_parameters)


def _n_actions(params: GameParams) -> int | None:
    """The number of actions of a discrete sheep action set (``None``: continuous)."""
    if params.sheep_action == "continuous":
        return None
    return params.n_deflections if params.sheep_action == "discrete" else 2


def _expected(params: GameParams, n: int) -> str:
    k = _n_actions(params)
    if k is None:
        return f"floats of shape ({n}, 1) or ({n},) with finite values in [-1, 1]"
    return f"integers (not bools) of shape ({n},) or ({n}, 1), or one-hot rows ({n}, {k}), with values in [0, {k - 1}]"


def _describe(a) -> str:
    return f"{type(a).__name__} of shape {getattr(a, 'shape', None)}, dtype {getattr(a, 'dtype', None)}"


def normalise_actions(actions, n: int, params: GameParams, source: str = "the policy") -> np.ndarray:
    """A batch of ``n`` sheep actions for ``params.sheep_action`` as the
    project's policies give them (module docstring), or :class:`ValueError`."""
    kind = params.sheep_action

    def refuse(got: str):
        raise ValueError(f"{source} returned {got} for a batch of {n} observations; "
                         f"sheep_action={kind!r} expects {_expected(params, n)}")

    if hasattr(actions, "detach") and hasattr(actions, "cpu"):  # a torch tensor
        actions = actions.detach().cpu().numpy()
    if isinstance(actions, tuple):
        refuse(f"a tuple of {len(actions)} (an SB3-style (actions, state) pair? return the actions only)")
    try:
        a = np.asarray(actions)
    except Exception:
        refuse(repr(actions)[:200])
    k = _n_actions(params)
    if k is None:
        if a.shape not in ((n,), (n, 1)) or a.dtype.kind != "f":
            refuse(_describe(a))
        a = a.reshape(n, 1)
        if a.dtype not in (np.float32, np.float64):
            a = a.astype(np.float32)
        bad = ~((a[:, 0] >= -1.0) & (a[:, 0] <= 1.0))  # NaN too
    else:
        if a.shape == (n, k) and k > 1 and a.dtype.kind in "biu" and np.all(np.count_nonzero(a, axis=1) == 1) \
                and np.all((a == 0) | (a == 1)):
            a = np.argmax(a, axis=1)  # one-hot rows (TorchRL's OneHot specs)
        elif a.shape in ((n,), (n, 1)) and a.dtype.kind in "iu":
            a = a.reshape(n)
        else:
            hint = " (Q-values? return their argmax)" if a.shape == (n, k) and a.dtype.kind == "f" else ""
            refuse(_describe(a) + hint)
        a = a.astype(np.int64)
        bad = ~((a >= 0) & (a < k))
    if bad.any():
        i = int(np.argmax(bad))
        refuse(f"the value {a.reshape(n, -1)[i].tolist()!r} at index {i} (as {_describe(a)})")
    return a


class AdaptedSheep(Policy):
    """A sheep policy of the project made from any accepted policy (module
    docstring): ``call(obs) -> raw actions``, then :func:`normalise_actions`.
    A stochastic inner policy's ``seed`` method is kept, so the grade seeds it."""

    agent = "sheep"

    def __init__(self, call, params: GameParams, kind: str, inner):
        super().__init__(params)
        self._call = call
        self.kind = kind
        self.inner = inner
        if callable(getattr(inner, "seed", None)):
            self.seed = inner.seed

    def __call__(self, obs):
        return normalise_actions(self._call(obs), np.shape(obs)[0], self.params, f"the {self.kind} {self._name()}")

    def _name(self) -> str:
        return getattr(self.inner, "__qualname__", None) or type(self.inner).__name__

    def __repr__(self):
        return f"AdaptedSheep({self.kind}: {self._name()})"


def _is_tensordict_module(policy) -> bool:
    # Only an object of a class from an imported tensordict can be one, so
    # tensordict (and torch) are imported only when such an object is given.
    nn = sys.modules.get("tensordict.nn")
    return nn is not None and isinstance(policy, nn.TensorDictModuleBase)


def _tensordict_call(module):
    import torch
    from tensordict import TensorDict
    from tensordict.nn import InteractionType, set_interaction_type

    in_keys, out_keys = list(module.in_keys), list(module.out_keys)
    if not in_keys or not out_keys:
        raise ValueError(f"the TensorDict module {type(module).__name__} has in_keys={in_keys}, "
                         f"out_keys={out_keys}; it needs an observation in_key and an action out_key")
    obs_key = in_keys[0]
    action_key = "action" if "action" in out_keys else out_keys[0]
    param = next(iter(module.parameters()), None) if hasattr(module, "parameters") else None
    device = param.device if param is not None else torch.device("cpu")
    dtype = param.dtype if param is not None and param.is_floating_point() else torch.float32

    def call(obs):
        x = torch.as_tensor(np.asarray(obs), dtype=dtype, device=device)
        td = TensorDict({}, batch_size=[x.shape[0]], device=device)
        td.set(obs_key, x)
        with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
            out = module(td)
        return out.get(action_key)

    return call


def _sb3_call(model, params: GameParams):
    # Spaces checked up front where the model has them (SB3's do), with the game's words.
    space = getattr(model, "observation_space", None)
    if space is not None and getattr(space, "shape", None) != (7,):
        raise ValueError(f"the model's observation space is {space}; this game's observations have shape (7,) "
                         f"(rows {OBSERVATION_ROWS})")
    space, want = getattr(model, "action_space", None), sheep_action_space(params)
    if space is not None and space != want:
        raise ValueError(f"the model's action space is {space}, but sheep_action={params.sheep_action!r} "
                         f"needs {want}; train it on the same game")

    def call(obs):
        out = model.predict(obs, deterministic=True)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise ValueError(f"{type(model).__name__}.predict returned {_describe(out)}; expected (actions, state)")
        return out[0]

    return call


def as_sheep_policy(policy, params: GameParams) -> Policy:
    """``policy`` (any kind the module docstring accepts) as a project sheep
    policy for the game ``params``, probed once on a small batch."""
    if isinstance(policy, Policy):
        if policy.agent != "sheep":
            raise ValueError(f"invalid policy={policy!r}: it plays the {policy.agent or 'unknown agent'}; "
                             "grade takes a sheep policy")
        if policy.params != params:
            diff = {f: (getattr(policy.params, f), getattr(params, f)) for f in PARAM_NAMES
                    if getattr(policy.params, f) != getattr(params, f)}
            raise ValueError(f"invalid policy={policy!r}: it was made for another game; its parameters "
                             f"differ from the graded game's as (its, graded): {diff}. Pass the same game "
                             "parameters to grade, or make the policy for this game")
        adapted = AdaptedSheep(policy, params, "project policy", policy)
    elif _is_tensordict_module(policy):
        adapted = AdaptedSheep(_tensordict_call(policy), params, "TensorDict module", policy)
    elif callable(getattr(policy, "predict", None)):
        adapted = AdaptedSheep(_sb3_call(policy, params), params, "predict() model", policy)
    elif callable(policy):
        if getattr(policy, "agent", "sheep") != "sheep":
            raise ValueError(f"invalid policy={policy!r}: it plays the {policy.agent}; grade takes a sheep policy")
        adapted = AdaptedSheep(policy, params, "callable", policy)
    else:
        raise TypeError(f"invalid policy={policy!r} (type {type(policy).__name__}): expected a project Policy, "
                        "a TensorDict module, a model with predict(obs, deterministic=True) (SB3) or a callable "
                        "from observations (N, 7) to actions")
    _probe(adapted, params)
    return adapted


def _probe(sheep: AdaptedSheep, params: GameParams):
    """Call the policy once on a few start observations, so that a wrong
    policy fails now, with what it was given, rather than in the long run."""
    obs = evaluation.first_observations(evaluation.start_states(PROBE_EPISODES, params, 0), params)
    try:
        raw = sheep._call(obs)
    except Exception as err:
        torch = sys.modules.get("torch")
        hint = ("; a plain torch module gets NumPy arrays here: wrap it in a tensordict.nn.TensorDictModule, "
                "or in a function that converts the observations to a tensor"
                if torch is not None and isinstance(sheep.inner, torch.nn.Module) else "")
        raise ValueError(f"the {sheep.kind} {sheep._name()} failed on a batch of observations of shape {obs.shape}, "
                         f"dtype {obs.dtype} (a float32 NumPy array; rows {OBSERVATION_ROWS}): "
                         f"{type(err).__name__}: {err}{hint}") from err
    normalise_actions(raw, obs.shape[0], params, f"the {sheep.kind} {sheep._name()}")


def grade(policy, *, episodes: int = grading.FINAL_EPISODES, seed: int = 0, dog=None,
          resolution_error: bool = False, **game_parameters) -> dict:
    """Grade a sheep policy of any accepted kind (module docstring) in the game
    of ``game_parameters`` (``GameParams``' keywords; the defaults are the
    paper's main experiment, η = 2 with the attenuated action set).

    ``episodes`` and ``seed``: the canonical starts graded
    (:func:`dogsheep_marl.evaluation.start_states`). ``dog``: a dog policy,
    ``None`` for eq. 11's scripted dog (the oracle is solved for it; for
    another dog the oracle fields are ``None``). ``resolution_error``: also
    solve the oracle at the ``"fine"`` resolution to give the DP estimate's
    error. Off by default: that second solve costs several times the first
    (on the project's loaded 2-core machine, at η = 2: attenuated 0.6 s then
    2.1 s, continuous 7 s then 44 s; minutes for ``discrete`` or large η, see
    ``docs/oracle.md``, and the cost guard refuses the largest), and nothing
    else in the grade (the paired comparison with the oracle on the same
    starts) depends on it: ``dp["resolution_error"]`` stays ``None`` and
    ``dp["above_dp"]`` compares with the DP estimate alone.

    Returns :func:`dogsheep_marl.grading.grade`'s dict (its module docstring
    documents each field); :func:`dogsheep_marl.grading.format_grade` prints it.
    """
    params = game_params(**game_parameters)
    if dog is not None:
        if not callable(dog) or getattr(dog, "agent", "dog") != "dog":
            raise ValueError(f"invalid dog={dog!r}: must be None (the scripted dog) or a dog policy")
        if isinstance(dog, Policy) and dog.params != params:
            raise ValueError(f"invalid dog={dog!r}: it was made for {dog.params}, not the graded game {params}")
    sheep = as_sheep_policy(policy, params)
    return grading.grade(sheep, params, dog, episodes, seed, resolution_error=resolution_error)


# -- Stable-Baselines3 -------------------------------------------------------------------------
def sb3_vec_env(envs):
    """A Stable-Baselines3 ``VecEnv`` over a native Gymnasium vector env of this
    project (``gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", ...,
    vectorization_mode="vector_entry_point")``).

    SB3 2.x takes its own ``VecEnv`` or a single ``gymnasium.Env``, not a
    ``gymnasium.vector.VectorEnv``. This adapter is thin: one ``step`` of the
    vector env for all games, then, for the games that ended, a
    ``reset(options={"reset_mask": done})`` of those games only, so SB3 gets
    its convention (the new start's observation on the step a game ends, the
    final one in ``info["terminal_observation"]``, truncation as
    ``info["TimeLimit.truncated"]``) instead of Gymnasium's next-step
    autoreset. Rewards are given as float32, as SB3's ``DummyVecEnv`` gives
    them. ``seed`` reaches the vector env's one generator (SB3's per-env seeds
    ``s, s + 1, ...`` are collapsed to the first).
    """
    from stable_baselines3.common.vec_env import VecEnv

    class DogSheepSB3VecEnv(VecEnv):
        def __init__(self, envs):
            self.envs = envs
            self._actions = None
            super().__init__(envs.num_envs, envs.single_observation_space, envs.single_action_space)

        def reset(self):
            seed = self._seeds[0]
            obs, _ = self.envs.reset(seed=None if seed is None else int(seed))
            self._reset_seeds()
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.envs.step(self._actions)
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                for i in np.flatnonzero(done):
                    infos[i] = {"terminal_observation": obs[i], "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                                "outcome": int(info["outcome"][i])}
                obs, _ = self.envs.reset(options={"reset_mask": done})
            return obs, reward.astype(np.float32), done, infos

        def close(self):
            self.envs.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.envs, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.envs, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.envs, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    return DogSheepSB3VecEnv(envs)
