"""Who plays in self-play: the seats' roles, the seeds of the two sides, and which sheep and dog a run ends with.

Both self-play trainers (:mod:`.selfplay`, :mod:`.selfplay_collector`) follow these rules:
:func:`draw_roles` decides what acts in each seat, :func:`side_seed` seeds each side's
networks, and :class:`SheepSelection` and :class:`DogSelection` (``selfplay.sheep_selection``,
``selfplay.dog_selection``) name the sheep and the dog a run ends with.
"""

from __future__ import annotations

import numpy as np
from tensordict.nn import TensorDictModuleBase

from .. import grading
from .run_base import derive_seed, validation_seed
from .selfplay_config import SIDES

ROLES = ("learn", "frozen", "past")


def other(side: str) -> str:
    return "sheep" if side == "dog" else "dog"


def draw_roles(sp, episodes: int, has_past: dict, rng: np.random.Generator) -> dict:
    """What acts in each seat for the next episode (module docstring), both
    trainers' rule: under ``alternating`` the phase's learner learns and the other
    side is frozen, under ``simultaneous`` both learn; then, with probability
    ``sp.pool_probability``, one learning side whose opponent has a past snapshot
    (``has_past[opponent]``) meets one: that opponent's seat is ``"past"``.
    Returns ``{side: "learn" | "frozen" | "past"}``."""
    if sp.schedule == "alternating":
        learner = sp.first if (episodes // sp.phase_episodes) % 2 == 0 else other(sp.first)
        roles = {learner: "learn", other(learner): "frozen"}
    else:
        roles = {side: "learn" for side in SIDES}
    could = [side for side in SIDES if roles[side] == "learn" and has_past[other(side)]]
    if could and rng.random() < sp.pool_probability:
        side = could[int(rng.integers(len(could)))]
        roles[other(side)] = "past"
    return roles


class Seat(TensorDictModuleBase):
    """One side's place in the collector's policy: whatever acts for its group now."""

    def __init__(self, side: str, actor):
        super().__init__()
        self.in_keys = [(side, "observation")]
        self.out_keys = [(side, "action")]
        self.actor = actor

    def forward(self, tensordict):
        return self.actor(tensordict)


class Selection:
    """Which of its graded policies of one side a self-play run ends with.

    * ``last``: the final policy.
    * ``least_exploitable``: the run ends with the graded iterate whose
      periodic grading's :meth:`score` was best, the first of equals; policies the
      grading could not score (``None``) are not candidates.

    :class:`SheepSelection` and :class:`DogSelection` say what is scored."""


    def __init__(self, rule: str):
        self.rule = rule
        self.best = None  # {"episodes", "score", "policy"}

    @property
    def on(self) -> bool:
        return self.rule == "least_exploitable"

    def score(self, row: dict) -> float | None:
        """How good the graded policy of a periodic grading's ``row`` is: higher is better."""
        raise NotImplementedError

    def offer(self, row: dict, policy_state: dict) -> None:
        """A periodic grading's row and the graded policy's state: kept if it is the best so
        far (``least_exploitable``; ``last`` keeps nothing)."""
        score = self.score(row)
        if self.on and score is not None and (self.best is None or score > self.best["score"]):
            self.best = {"episodes": row["episodes"], "score": score,
                         "policy": {"architecture": policy_state["architecture"],
                                    "state_dict": {k: v.detach().clone() for k, v in policy_state["state_dict"].items()}}}

    def final(self, last_policy_state: dict) -> dict:
        """The policy state the run ends with."""
        return self.best["policy"] if self.best is not None else last_policy_state


class SheepSelection(Selection):
    """Which of its sheep a self-play run ends with (``selfplay.sheep_selection``).

    Under ``least_exploitable``, at every periodic grading the greedy sheep also
    plays ``periodic_eval_episodes`` validation starts
    (:func:`.run_base.validation_seed`, never the final grade's) against the
    strongest dog the rules give for it (:func:`dogsheep_marl.grading.worst_case`:
    the stronger of the dog's DP best response to this sheep and the game's
    min-max dog); the run ends with the sheep that kept the most, its least
    exploitable iterate. No sheep can keep more than the game's value, and
    one that keeps the value plays the game's equilibrium. The choice sees
    only the sheep and the rules: the learned dog, the pools and the final
    grade's starts play no part. (Where eq. 11 is the min-max dog, at every
    η ≤ 4 to the grid's resolution, ``docs/game_value.md``, a sheep's worst
    case is then never above its play against eq. 11: the game makes the
    least exploitable sheep one that plays the scripted dog well.)
    """

    def __init__(self, rule: str, n_episodes: int, eval_seed: int):
        super().__init__(rule)
        self.n_episodes, self.seed = n_episodes, validation_seed(eval_seed)

    def worst_case(self, sheep, params) -> dict:
        """The sheep's worst case (:func:`grading.worst_case`) on the validation starts, whichever
        the rule: every periodic grading measures the sheep's exploitability by it
        (:mod:`.selfplay_exploitability`); only ``least_exploitable`` chooses by it."""
        return grading.worst_case(sheep, params, self.n_episodes, self.seed)

    def score(self, row: dict) -> float | None:
        return row.get("sheep_worst_case")

    def selected(self) -> dict | None:
        """``{"episodes", "validation_worst_case", "validation_episodes"}`` of the chosen sheep, or ``None``."""
        if self.best is None:
            return None
        return {"episodes": self.best["episodes"], "validation_worst_case": self.best["score"],
                "validation_episodes": self.n_episodes}


class DogSelection(Selection):
    """Which of its dogs a self-play run ends with (``selfplay.dog_selection``).

    Under ``least_exploitable`` the run ends with the graded dog whose exact best
    response escapes least: the periodic grading's ``dog_best_response``, the
    oracle's escape probability over the whole spawn against that dog
    (:func:`dogsheep_marl.grading.best_response`), which is the dog's
    exploitability plus the game's value. It is not estimated on sampled starts,
    so choosing by it adds no sampling optimism: the chosen dog's final grade is
    the same number (to the DP's resolution, as every dog's grade). It needs a dog
    that reads only ``(rs, Δθ)`` (``dog_model.observation=relative``), whose best
    response the DP solves; the choice sees only the dog and the rules.
    """

    def score(self, row: dict) -> float | None:
        conceded = row.get("dog_best_response")
        return None if conceded is None else -conceded

    def selected(self) -> dict | None:
        """``{"episodes", "best_response"}`` of the chosen dog, or ``None``."""
        if self.best is None:
            return None
        return {"episodes": self.best["episodes"], "best_response": -self.best["score"]}


def selections(selfplay, budget, eval_seed: int) -> dict:
    """``{side: its Selection}`` of a run's ``selfplay`` and ``budget`` sections."""
    return {"sheep": SheepSelection(selfplay.sheep_selection, budget.periodic_eval_episodes, eval_seed),
            "dog": DogSelection(selfplay.dog_selection)}


def side_seed(seed: int, side: str) -> int:
    """The seed of a side's initial networks in a self-play run of ``seed``: the run's seed
    for the sheep (as its scripted-dog run of that seed), a derived one for the dog.
    Both self-play trainers seed this way."""
    return seed if side == "sheep" else derive_seed(seed, "dog")
