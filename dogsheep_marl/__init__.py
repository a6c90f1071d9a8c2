"""dogsheep-marl: the dog–sheep pursuit–evasion game (Xu, Zhang, Wang & Dong, 2022)
as a PettingZoo environment, with its analysis, an exact oracle and TorchRL training."""

from gymnasium.envs.registration import register, registry

from .params import GameParams
from .rules import Outcome, Region

__version__ = "0.1.0"
__all__ = ["GameParams", "Outcome", "Region", "__version__"]

for _name, _entry in (
    ("SheepVsDog-v0", "dogsheep_marl.envs.single_agent:SheepVsDog"),
    ("DogVsSheep-v0", "dogsheep_marl.envs.single_agent:DogVsSheep"),
):
    if _name not in registry:
        register(id=_name, entry_point=_entry)
