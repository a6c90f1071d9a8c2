"""The private TorchRL and tensordict attributes this package relies on, in one place.

Each is used because no public API gives the same thing; each accessor says
why. :data:`TESTED` names the versions they were checked against, and
``tests/test_compat.py`` fails when one of them changes (an attribute gone or
of another kind), so a TorchRL or tensordict upgrade shows here first.
"""

from __future__ import annotations

import warnings

from tensordict import TensorDict

TESTED = {"torchrl": "0.14", "tensordict": "0.14"}


def check_versions() -> list[str]:
    """The installed TorchRL and tensordict versions outside :data:`TESTED`, with a warning for each."""
    import tensordict
    import torchrl

    untested = []
    for module in (torchrl, tensordict):
        name, version = module.__name__, module.__version__
        if not version.startswith(TESTED[name] + "."):
            untested.append(f"{name} {version}")
            warnings.warn(f"{name} {version} is not the tested {TESTED[name]}.x: dogsheep_marl.compat's private "
                          "attributes may have changed (run tests/test_compat.py)", stacklevel=2)
    return untested


def new_tensordict(entries: dict, batch_size, device):
    """``TensorDict._new_unsafe``: a TensorDict from entries already of the right
    shapes, without the validation the public constructor does (a tenth of a
    step of the batched env at small batch sizes)."""
    return TensorDict._new_unsafe(entries, batch_size, device)


def wrapped_env(wrapper):
    """``PettingZooWrapper._env``: the PettingZoo env a TorchRL wrapper holds
    (its game state and generator are snapshot for an exact resume)."""
    return wrapper._env


def collector_carrier(collector):
    """``Collector._carrier``: the observation a TorchRL collector carries between
    batches (its checkpointing does not save it; an exact resume puts it back)."""
    return collector._carrier


def csv_logger_rows(logger) -> dict:
    """``CSVLogger.experiment.scalars``: the rows a TorchRL CSV logger holds, by
    name (a resumed run rewrites its CSV files from them)."""
    return logger.experiment.scalars
