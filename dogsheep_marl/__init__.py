"""dogsheep-marl: the dog–sheep pursuit–evasion game (Xu, Zhang, Wang & Dong, 2022)
as a PettingZoo environment, with its analysis, an exact oracle and TorchRL training."""

from gymnasium.envs.registration import register, registry

from .params import GameParams
from .rules import Outcome, Region

__version__ = "0.1.0"
__all__ = ["GameParams", "Outcome", "Region", "__version__"]

for _name, _entry, _vector_entry in (
    ("SheepVsDog-v0", "dogsheep_marl.envs.single_agent:SheepVsDog", "dogsheep_marl.envs.vector:SheepVsDogVector"),
    ("DogVsSheep-v0", "dogsheep_marl.envs.single_agent:DogVsSheep", "dogsheep_marl.envs.vector:DogVsSheepVector"),
):
    if _name not in registry:
        register(id=_name, entry_point=_entry, vector_entry_point=_vector_entry)


def __getattr__(name):
    # ``dogsheep_marl.grade`` (dogsheep_marl.adapters.grade), imported on first
    # use so that ``import dogsheep_marl`` stays light (no torch, no oracle).
    if name == "grade":
        from .adapters import grade

        return grade
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
