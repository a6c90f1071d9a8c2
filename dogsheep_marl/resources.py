"""Where the project's shipped folders are: the Hydra configs (with the
reproduction presets and launchers) and the training scripts.

The source of truth is the checkout's top-level ``configs/`` and ``train/``. A
wheel (``pip install .``) carries the same two folders inside the package, as
``dogsheep_marl/configs/`` and ``dogsheep_marl/train/`` (``pyproject.toml``
maps them in), so an installed package finds them beside its own code; a source
checkout, and an editable install of one, finds them beside the package.
Everything that reaches these folders goes through here, never through
``Path(__file__).parents[...]``.

Nothing is ever written here: runs, reports and caches go to the current
directory, ``--runs``/``--out`` or ``$DOGSHEEP_CACHE_DIR``.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
TRAIN_SCRIPTS = ("dqn", "ddpg", "population", "selfplay", "reproduce", "imitation")


def _shipped(name: str) -> Path:
    """The folder ``name`` inside the installed package, else beside it in a checkout."""
    installed = PACKAGE / name
    if installed.is_dir():
        return installed
    checkout = PACKAGE.parent
    if (checkout / name).is_dir() and (checkout / "pyproject.toml").is_file():
        return checkout / name
    raise FileNotFoundError(f"the package's {name}/ folder is missing: looked for {installed} (an installed wheel) "
                            f"and {checkout / name} (a source checkout); reinstall dogsheep-marl")


def config_dir() -> Path:
    """The Hydra config folder (``configs/``): ``dqn.yaml``, ``ddpg.yaml``, ``selfplay.yaml`` and their groups."""
    return _shipped("configs")


def preset_dir() -> Path:
    """The reproduction presets (``configs/reproduce/*.yaml``)."""
    return config_dir() / "reproduce"


def launcher_dir() -> Path:
    """The Hydra launcher configs a preset may name (``configs/hydra/launcher/*.yaml``)."""
    return config_dir() / "hydra" / "launcher"


def train_script(name: str) -> Path:
    """The entry script ``train/<name>.py`` (``dqn``, ``ddpg``, ``selfplay`` or ``reproduce``)."""
    if name not in TRAIN_SCRIPTS:
        raise ValueError(f"unknown training script {name!r}; known: {list(TRAIN_SCRIPTS)}")
    return _shipped("train") / f"{name}.py"
