"""The project's dedicated errors: the ones an entry script turns into a one-line message.

Each is a :class:`ValueError`, so code that catches ``ValueError`` keeps
working; the entry scripts (``train/*.py``, ``train/reproduce.py``) catch only
these (:data:`USER_ERRORS`), so a ``ValueError`` from a bug deep in training
keeps its traceback.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A bad training, self-play or reproduction config: names the key, the value and what is allowed."""


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, of another format, or does not fit."""


class OracleTooLarge(ValueError):
    """An oracle solve whose estimated tables or time exceed the limit
    (:func:`dogsheep_marl.analysis.oracle.estimate_cost`); the message names the
    parameter that makes it large, the estimate and how to allow it. Also
    importable as ``dogsheep_marl.analysis.oracle.OracleTooLarge``."""


USER_ERRORS = (ConfigError, CheckpointError, OracleTooLarge)
"""What the entry scripts print as ``error: ...`` instead of a traceback."""
