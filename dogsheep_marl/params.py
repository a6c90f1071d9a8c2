"""The parameters of the dog–sheep game, validated once, shared by every backend."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

SHEEP_ACTION_SETS = ("attenuated", "fixed", "discrete", "continuous")
DOG_ACTION_SETS = ("continuous", "discrete")
SHEEP_SPAWNS = ("uniform_radius", "uniform_area")


def _fail(name: str, value, allowed: str):
    raise ValueError(f"invalid {name}={value!r}: {allowed}")


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) and math.isfinite(x)


@dataclass(frozen=True)
class GameParams:
    """Every parameter of ``dogsheep_v0``; defaults are the paper's main experiment.

    Construction validates every field and raises :class:`ValueError` naming the
    parameter, the value and what is allowed.
    """

    radius: float = 200.0
    dog_speed: float = 16.0
    speed_ratio: float = 2.0
    dog_size: float = 10.0
    sheep_size: float = 10.0
    max_cycles: int = 500
    sheep_action: str = "attenuated"
    fixed_deflection: float = math.pi / 4
    n_deflections: int = 181
    dog_action: str = "continuous"
    timeout_reward: bool = True
    timeout_scale: float = 1.0 / 15.0
    sheep_spawn: str = "uniform_radius"
    # Derived quantities, filled in by __post_init__.
    sheep_speed: float = field(init=False, repr=False)
    capture_distance: float = field(init=False, repr=False)
    r0: float = field(init=False, repr=False)
    log_speed_ratio: float = field(init=False, repr=False)

    def __post_init__(self):
        for name in ("radius", "dog_speed", "speed_ratio"):
            v = getattr(self, name)
            if not _is_real(v) or v <= 0:
                _fail(name, v, "must be a finite number > 0")
        for name in ("dog_size", "sheep_size", "timeout_scale", "fixed_deflection"):
            v = getattr(self, name)
            if not _is_real(v):
                _fail(name, v, "must be a finite number")
        if self.dog_size < 0:
            _fail("dog_size", self.dog_size, "must be >= 0")
        if self.sheep_size < 0:
            _fail("sheep_size", self.sheep_size, "must be >= 0")
        if self.dog_size + self.sheep_size >= self.radius:
            _fail(
                "dog_size + sheep_size",
                self.dog_size + self.sheep_size,
                f"the capture distance must be < radius={self.radius}",
            )
        if not isinstance(self.timeout_reward, (bool, np.bool_)):
            _fail("timeout_reward", self.timeout_reward, "must be True or False")
        object.__setattr__(self, "timeout_reward", bool(self.timeout_reward))
        if self.timeout_reward and self.speed_ratio <= 1:
            _fail(
                "speed_ratio",
                self.speed_ratio,
                "must be > 1 while timeout_reward=True (eq. 20 takes a logarithm to base speed_ratio)",
            )
        if self.timeout_scale < 0:
            _fail("timeout_scale", self.timeout_scale, "must be >= 0")
        for name, lowest in (("max_cycles", 1), ("n_deflections", 2)):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral) or v < lowest:
                _fail(name, v, f"must be an integer >= {lowest}")
            object.__setattr__(self, name, int(v))
        if not 0 < self.fixed_deflection <= math.pi / 2:
            _fail("fixed_deflection", self.fixed_deflection, "must be in (0, pi/2]")
        for name, allowed in (
            ("sheep_action", SHEEP_ACTION_SETS),
            ("dog_action", DOG_ACTION_SETS),
            ("sheep_spawn", SHEEP_SPAWNS),
        ):
            v = getattr(self, name)
            if v not in allowed:
                _fail(name, v, f"must be one of {list(allowed)}")
        # Integers are accepted for the float fields; store floats so every
        # backend computes in the same float64 arithmetic.
        for name in ("radius", "dog_speed", "speed_ratio", "dog_size", "sheep_size",
                     "fixed_deflection", "timeout_scale"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "sheep_speed", self.dog_speed / self.speed_ratio)
        object.__setattr__(self, "capture_distance", self.dog_size + self.sheep_size)
        object.__setattr__(self, "r0", self.radius / self.speed_ratio)
        object.__setattr__(self, "log_speed_ratio", math.log(self.speed_ratio))  # eq. 20's base

    def replace(self, **changes) -> "GameParams":
        """A copy with some fields changed (and validated again)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """The constructor keywords, e.g. for configs and provenance."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}


PARAM_NAMES = tuple(f.name for f in dataclasses.fields(GameParams) if f.init)


# The fields a batch of games must share: they choose the action sets, the spawn
# rule and the shapes of everything (the rules branch on them in Python).
SHARED_FIELDS = ("sheep_action", "dog_action", "sheep_spawn", "n_deflections")
DERIVED_FIELDS = ("sheep_speed", "capture_distance", "r0", "log_speed_ratio")


class GameBatch:
    """The parameters of ``N`` games played at once, each game with its own.

    It reads like a :class:`GameParams`: every field is an attribute, so the
    rules (:mod:`dogsheep_marl.rules`) take it where they take one game's
    parameters. A field on which all games agree is that one value; a field on
    which they differ is an array of shape ``[N]`` (made by ``array``, e.g.
    ``torch.as_tensor``), and the element-wise rules then give each game its
    own. :data:`SHARED_FIELDS` (the action sets, the spawn rule and the
    discrete set's size) decide shapes and branches and must be the same for
    every game: a batch that mixes them is refused with a :class:`ValueError`.

    ``games`` keeps the games' own :class:`GameParams`; :meth:`rows` is the
    batch of some of them (the games being restarted, say).
    """

    def __init__(self, games, array):
        games = tuple(g if isinstance(g, GameParams) else GameParams(**g) for g in games)
        if not games:
            raise ValueError("invalid games=(): a batch needs at least one game")
        for name in SHARED_FIELDS:
            values = sorted({repr(getattr(g, name)) for g in games})
            if len(values) > 1:
                raise ValueError(f"invalid games: {name} differs between games ({', '.join(values)}); "
                                 f"one batch must share {list(SHARED_FIELDS)}")
        self.games = games
        self._array = array
        for name in PARAM_NAMES + DERIVED_FIELDS:
            values = [getattr(g, name) for g in games]
            first = values[0]
            setattr(self, name, first if all(v == first for v in values) else array(values))

    @property
    def varying(self) -> tuple[str, ...]:
        """The fields that differ between games."""
        return tuple(n for n in PARAM_NAMES + DERIVED_FIELDS if not isinstance(getattr(self, n), (bool, int, float, str)))

    def __len__(self) -> int:
        return len(self.games)

    def rows(self, index) -> "GameBatch":
        """The parameters of the games ``index`` (positions: an integer array or tensor),
        or of all for ``None``: the varying fields indexed, the others shared."""
        if index is None or not self.varying:
            return self
        out = object.__new__(GameBatch)
        out.__dict__.update(self.__dict__)
        positions = [int(i) for i in index]
        out.games = tuple(self.games[i] for i in positions)
        for name in self.varying:
            setattr(out, name, getattr(self, name)[index])
        return out

    def __repr__(self) -> str:
        return f"GameBatch({len(self)} games, varying {list(self.varying)})"
