"""The values a config's key may take: the rules its schema names, beside its keys.

A schema of :mod:`.schema` names the rule of each of its keys in ``RULES`` (a class
attribute, not a key: ``"gamma": Interval("(0, 1]")``); a subclass adds to its bases'
(:func:`rules`). :func:`.schema_check.check_values` holds a config to them: the one place
of the configs' ranges and choices. A learner's schema also gives ``relations``, what
relates its keys (a replay holds a batch); what relates sections to each other is
:mod:`.config`'s to check. Each rule's ``problem(value, section)`` is ``None`` or what is
allowed, in the words of the error (``must be a number in (0.0, 1.0]``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping


class Interval:
    """A finite number in an interval written as in mathematics, ``"(0, 1]"``, ``"[0, inf)"``;
    a bound may be another key of the section (``"[0, eps_init]"``: at most its value)."""

    def __init__(self, text: str):
        self.low_open, self.high_open = text[0] == "(", text[-1] == ")"
        self.low, self.high = (b.strip() for b in text[1:-1].split(","))

    def _bound(self, bound: str, section: Mapping) -> float:
        return float(section[bound]) if bound in section else float(bound)

    def problem(self, v, section: Mapping) -> str | None:
        low, high = self._bound(self.low, section), self._bound(self.high, section)
        finite = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if finite and (v > low if self.low_open else v >= low) and (v < high if self.high_open else v <= high):
            return None
        hi = f"{high})" if self.high_open or high == math.inf else f"{high}]"
        return f"must be a number in {'(' if self.low_open else '['}{low}, {hi}"


class AtLeast:
    """An integer ``>= lowest``."""

    def __init__(self, lowest: int):
        self.lowest = lowest

    def problem(self, v, section: Mapping) -> str | None:
        return None if v >= self.lowest else f"must be an integer >= {self.lowest}"


class OneOf:
    """One of some values."""

    def __init__(self, allowed):
        self.allowed = tuple(allowed)

    def problem(self, v, section: Mapping) -> str | None:
        return None if v in self.allowed else f"must be one of {list(self.allowed)}"


class Widths:
    """A network's hidden layers: a non-empty list of widths."""

    def problem(self, v, section: Mapping) -> str | None:
        return None if v and all(n >= 1 for n in v) else "must be a non-empty list of layer widths (integers >= 1)"


class RunName:
    """A name that can be a folder's: non-empty, without ``/``."""

    def problem(self, v, section: Mapping) -> str | None:
        return None if v and "/" not in v else "must be a non-empty name without '/'"


class NotEmpty:
    """A string that is not empty (a path: ``what`` it must be)."""

    def __init__(self, what: str):
        self.what = what

    def problem(self, v, section: Mapping) -> str | None:
        return None if v != "" else f"must be {self.what}"


class Prefixed:
    """A string ``prefix`` followed by something (``checkpoint:PATH``), ``what`` it names."""

    def __init__(self, prefix: str, what: str):
        self.prefix, self.what = prefix, what

    def problem(self, v, section: Mapping) -> str | None:
        return None if v.startswith(self.prefix) and v != self.prefix else f"must be null or '{self.prefix}PATH' ({self.what})"


class Null:
    """Only ``null`` (the key is its base schema's, and means nothing here: ``why``)."""

    def __init__(self, why: str):
        self.why = why

    def problem(self, v, section: Mapping) -> str | None:
        return f"must be null: {self.why}"


class Fourier:
    """``[k, σ]``: an integer ``k >= 1`` and a finite ``σ > 0`` (Fourier features,
    :class:`~dogsheep_marl.training.models.FourierFeatures`)."""

    def problem(self, v, section: Mapping) -> str | None:
        ok = isinstance(v, (list, tuple)) and len(v) == 2 and isinstance(v[0], int) and not isinstance(v[0], bool) \
            and v[0] >= 1 and isinstance(v[1], (int, float)) and not isinstance(v[1], bool) and 0 < v[1] < math.inf
        return None if ok else "must be null or [k, sigma]: an integer k >= 1 and a finite sigma > 0"


POSITIVE = Interval("(0, inf)")  # a rate, a scale, a clip: any positive number


def rules(schema) -> dict:
    """``{key: rule}`` of a schema (a dataclass or an instance), its bases' first."""
    schema = schema if isinstance(schema, type) else type(schema)
    out = {}
    for klass in reversed(schema.__mro__):
        out.update(vars(klass).get("RULES", {}))
    return out
