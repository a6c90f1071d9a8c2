"""The evaluations the report needs beyond each run's own: every trained sheep,
the baselines and the oracles on the paper's 500 episodes and on a large N.

All are the canonical protocol (:func:`dogsheep_marl.evaluation.evaluate`)
against the scripted dog (eq. 11), on the same start states, under the paper's
reward (the time-out reward of eq. 20 on), so the mean rewards of DQN-T and
DDPG-T, trained without it, are comparable with the others' (their runs' own
evaluations, in ``results.json``, use the reward they trained with; escape rates
do not depend on the reward). Each result is cached in a JSON file with a key of
everything it depends on (for a run, the checkpoint's SHA-256), so rerunning
the report evaluates only what changed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .. import evaluation
from ..analysis import oracle
from ..atomic import write_json
from ..params import GameParams
from ..policies import ScriptedDog, make_policy
from ..training.checkpoint import load_policy
from ..training.loop import CHECKPOINT

PAPER_EPISODES = 500  # §6: "that of simulation episodes is 500"
NAMED_SHEEP = ("straight", "random", "kinematic", "tangent")
ORACLE_ACTION_SETS = ("attenuated", "continuous", "fixed")  # the ceilings of DQN, DDPG and DQN-A
REFERENCES = NAMED_SHEEP + tuple(f"oracle_{a}" for a in ORACLE_ACTION_SETS)
EVAL_FIELDS = ("episodes", "escape_rate", "ci_low", "ci_high", "mean_return", "capture_rate",
               "truncation_rate", "mean_length")


def paper_game(speed_ratio: float, sheep_action: str = "continuous") -> GameParams:
    """The paper's game (every default, the time-out reward on) at a speed ratio."""
    return GameParams(speed_ratio=float(speed_ratio), sheep_action=sheep_action)


def _cached(path: Path, key: dict, compute) -> dict:
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("key") == key:
            return saved["result"]
    result = compute()
    write_json(path, {"key": key, "result": result})
    return result


def _evaluate(sheep, params: GameParams, n_episodes: int, seed: int) -> dict:
    result = evaluation.evaluate(sheep, ScriptedDog(params), params, n_episodes, seed)
    return {k: result[k] for k in EVAL_FIELDS}


def evaluate_run(run_dir, n_episodes: int, seed: int) -> dict:
    """A run's trained sheep (its ``checkpoint.pt``) on ``n_episodes`` protocol
    starts under the paper's reward; cached in ``<run_dir>/evaluation_n<N>_seed<seed>.json``."""
    run_dir = Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    key = {"checkpoint_sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(), "episodes": n_episodes,
           "seed": seed, "protocol": evaluation.PROTOCOL_VERSION, "reward": "paper"}

    def compute():
        sheep = load_policy(str(ckpt))
        return _evaluate(sheep, sheep.params.replace(timeout_reward=True), n_episodes, seed)

    return _cached(run_dir / f"evaluation_n{n_episodes}_seed{seed}.json", key, compute)


def reference_policy(name: str, speed_ratio: float):
    """A reference sheep by name (:data:`REFERENCES`) and the game it plays:
    the named sheep with exact deflections (``sheep_action="continuous"``, as
    the training's baselines), an oracle in its own action set."""
    if name in NAMED_SHEEP:
        params = paper_game(speed_ratio)
        return make_policy(name, params), params
    action_set = name.removeprefix("oracle_")
    if name.startswith("oracle_") and action_set in ORACLE_ACTION_SETS:
        params = paper_game(speed_ratio, action_set)
        return oracle.solve(params).policy(), params
    raise ValueError(f"unknown reference sheep {name!r}; known: {list(REFERENCES)}")


def evaluate_reference(name: str, speed_ratio: float, n_episodes: int, seed: int, cache_dir) -> dict:
    """A reference sheep on ``n_episodes`` protocol starts; for an oracle also
    ``exact_escape_rate``, its escape probability (:func:`oracle.oracle_escape_rate`).
    Cached in ``cache_dir``."""
    key = {"sheep": name, "speed_ratio": float(speed_ratio), "episodes": n_episodes, "seed": seed,
           "protocol": evaluation.PROTOCOL_VERSION, "oracle_code": oracle.CODE_VERSION if name.startswith("oracle_") else None}

    def compute():
        sheep, params = reference_policy(name, speed_ratio)
        result = _evaluate(sheep, params, n_episodes, seed)
        if name.startswith("oracle_"):
            result["exact_escape_rate"] = sheep.solution.escape_probability()
        return result

    path = Path(cache_dir) / f"{name}_eta{float(speed_ratio)!r}_n{n_episodes}_seed{seed}.json"
    return _cached(path, key, compute)
