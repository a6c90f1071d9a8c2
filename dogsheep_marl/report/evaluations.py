"""The grades the report needs: every trained sheep, the baselines and the oracles, on the same starts.

Every number is :func:`dogsheep_marl.grading.grade` against the scripted dog
(eq. 11) on the preset's large N of protocol starts, under the paper's reward
(the time-out reward of eq. 20 on), so the mean rewards of DQN-T and DDPG-T,
trained without it, are comparable with the others' (their runs' own grades,
in ``results.json``, use the reward they trained with; escape rates do not
depend on the reward). The paper's 500-episode figure is the grade's ``paper``
column: the first 500 of the same starts. Each grade is cached in a JSON file
with a key of everything it depends on (for a run, the checkpoint's SHA-256;
always :func:`dogsheep_marl.provenance.code_hash` of the grading code), so
rerunning the report grades only what changed.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from .. import evaluation, grading
from ..analysis import oracle
from ..atomic import write_json
from ..params import SHEEP_ACTION_SETS, GameParams
from ..policies import make_policy
from ..provenance import code_hash
from ..training.checkpoint import load_policy
from ..runfiles import CHECKPOINT, RESULTS

PAPER_EPISODES = grading.PAPER_EPISODES
NAMED_SHEEP = ("straight", "random", "kinematic", "tangent")
ORACLE_ACTION_SETS = ("attenuated", "continuous", "fixed")  # the ceilings of DQN, DDPG and DQN-A, in Table 2
AWAY_ACTION_SETS = ("attenuated", "fixed")  # "always turn away", in DQN's and DQN-A's action sets
REFERENCES = NAMED_SHEEP + tuple(f"away_{a}" for a in AWAY_ACTION_SETS) + tuple(f"oracle_{a}" for a in ORACLE_ACTION_SETS)
FIXED_ANGLES = {"π/6": math.pi / 6, "π/4": math.pi / 4, "π/3": math.pi / 3}  # DQN-A's angle is not given by the paper


def paper_game(speed_ratio: float, sheep_action: str = "continuous", **changes) -> GameParams:
    """The paper's game (every default, the time-out reward on) at a speed ratio."""
    return GameParams(speed_ratio=float(speed_ratio), sheep_action=sheep_action, **changes)


def cached_json(path: Path, key: dict, compute) -> dict:
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("key") == key:
            return saved["result"]
    result = compute()
    write_json(path, {"key": key, "result": result})
    return result


def cache_key(resolution_error: bool = True, **fields) -> dict:
    """A cached grade's key; a grade without the DP's resolution error says so (one with
    it keeps the key it had before the choice existed)."""
    extra = {} if resolution_error else {"resolution_error": False}
    return {**fields, **extra, "protocol": evaluation.PROTOCOL_VERSION, "grade_code": code_hash("grade"), "reward": "paper"}


def grade_run(run_dir, n_episodes: int, seed: int, resolution_error: bool = True) -> dict:
    """A run's trained sheep (its ``checkpoint.pt``) graded on ``n_episodes``
    protocol starts under the paper's reward; cached in ``<run_dir>/grade_n<N>_seed<seed>.json``.
    A run whose own final grade (``results.json``) is this very grade (the same
    checkpoint, starts and grading code, trained under the paper's reward) is
    not graded again: a preset can grade its runs where it trains them."""
    run_dir = Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    sha = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    key = cache_key(resolution_error, checkpoint_sha256=sha, episodes=n_episodes, seed=seed)

    def compute():
        own = _own_grade(run_dir, sha, n_episodes, seed)
        if own is not None:
            return own
        sheep = load_policy(str(ckpt))
        return grading.grade(sheep, sheep.params.replace(timeout_reward=True), None, n_episodes, seed,
                             resolution_error=resolution_error)

    return cached_json(run_dir / f"grade_n{n_episodes}_seed{seed}.json", key, compute)


def _own_grade(run_dir: Path, sha: str, n_episodes: int, seed: int) -> dict | None:
    path = run_dir / RESULTS
    if not path.is_file():
        return None
    results = json.loads(path.read_text())
    g = results.get("grade") or {}
    same = (results.get("checkpoint_sha256") == sha and g.get("episodes") == n_episodes and g.get("seed") == seed
            and results.get("dog") == "scripted" and results.get("params", {}).get("timeout_reward") is True
            and results.get("provenance", {}).get("code_hash", {}).get("grade") == code_hash("grade"))
    return g if same else None


def reference_policy(name: str, speed_ratio: float):
    """A reference sheep by name (:data:`REFERENCES`) and the game it plays:
    the named sheep with exact deflections (``sheep_action="continuous"``, as
    the training's baselines), ``away_<set>`` and ``oracle_<set>`` in their own
    action set (the oracle of any set, ``oracle_discrete`` too: the ceiling of a model that acts
    in it, though Table 2 lists only :data:`ORACLE_ACTION_SETS`)."""
    if name in NAMED_SHEEP:
        params = paper_game(speed_ratio)
        return make_policy(name, params), params
    kind, _, action_set = name.partition("_")
    if kind == "away" and action_set in AWAY_ACTION_SETS:
        params = paper_game(speed_ratio, action_set)
        return make_policy("away", params), params
    if kind == "oracle" and action_set in SHEEP_ACTION_SETS:
        params = paper_game(speed_ratio, action_set)
        return oracle.solve(params).policy(), params
    raise ValueError(f"unknown reference sheep {name!r}; known: {list(REFERENCES)}")


def grade_reference(name: str, speed_ratio: float, n_episodes: int, seed: int, cache_dir,
                    resolution_error: bool = True) -> dict:
    """A reference sheep graded on ``n_episodes`` protocol starts. Cached in ``cache_dir``.
    ``resolution_error=False`` skips the fine-resolution solve that measures the DP's error."""
    key = cache_key(resolution_error, sheep=name, speed_ratio=float(speed_ratio), episodes=n_episodes, seed=seed)

    def compute():
        sheep, params = reference_policy(name, speed_ratio)
        return grading.grade(sheep, params, None, n_episodes, seed, resolution_error=resolution_error)

    path = Path(cache_dir) / f"{name}_eta{float(speed_ratio)!r}_n{n_episodes}_seed{seed}.json"
    return cached_json(path, key, compute)


def fixed_angle_ceilings(speed_ratios, cache_dir) -> list[dict]:
    """Per speed ratio, the DP's escape probability (the oracle's, against the
    scripted dog) of the fixed-turn action set at every angle of
    :data:`FIXED_ANGLES` beside the attenuated set's (eq. 19): which fixed
    angle DQN-A should have had. Cached in ``cache_dir``."""
    rows = []
    for eta in speed_ratios:
        key = cache_key(table="fixed_angle_ceilings", speed_ratio=float(eta), angles=sorted(FIXED_ANGLES.values()))

        def compute(eta=eta):
            row = {"speed_ratio": float(eta),
                   "attenuated": oracle.solve(paper_game(eta, "attenuated")).escape_probability()}
            for label, angle in FIXED_ANGLES.items():
                row[f"fixed {label}"] = oracle.solve(paper_game(eta, "fixed", fixed_deflection=angle)).escape_probability()
            return row

        rows.append(cached_json(Path(cache_dir) / f"fixed_angle_ceilings_eta{float(eta)!r}.json", key, compute))
    return rows
