"""A preset's run configs, composed through Hydra once per family of runs.

A preset plans hundreds of runs (the algorithm table: 385), and the runs of one model
differ only in their seed, speed ratio and run folder. Composing a config through Hydra
is slow (most of it building the defaults tree), so :func:`run_config` composes each
family's shared overrides once and sets each run's own values on a copy: the same plain
config as composing every override in one list, ``shared`` first and ``own`` after it
(``tests/test_compose.py`` holds the two equal for every kind of preset run). Writing the
algorithm table's spec files took 50 s when every run was composed, 5 s this way
(docs/reproduce.md).
"""

from __future__ import annotations

import copy
from functools import lru_cache

from omegaconf import OmegaConf

from ..resources import config_dir


@lru_cache(maxsize=256)
def _composed(folder: str, config_name: str, shared: tuple[str, ...]):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=folder, version_base="1.3"):
        return compose(config_name=config_name, overrides=list(shared))


def run_config(config_name: str, shared: list[str], own: dict) -> dict:
    """The resolved config (plain containers) that composing ``configs/<config_name>.yaml``
    with the overrides ``shared`` and then ``key=value`` for each of ``own`` (dotted keys,
    typed values: ``{"seed": 3, "env.speed_ratio": 2.0}``) gives."""
    from ..training.config import plain_config

    cfg = copy.deepcopy(_composed(str(config_dir()), config_name, tuple(shared)))
    for key, value in own.items():
        OmegaConf.update(cfg, key, value, merge=False)
    return plain_config(cfg)
