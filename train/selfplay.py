"""Self-play: train a dog and a sheep against each other, and grade both.

    python train/selfplay.py [model=dqn|ddpg|...] [dog_model=dqn|ddpg] [selfplay.schedule=alternating] [key=value ...]
    dogsheep train selfplay ...    # the same, installed (pip install .), from any folder

The config is ``configs/selfplay.yaml`` on the schemas' defaults (``dogsheep_marl/training/schema.py``,
in Hydra's ConfigStore once ``dogsheep_marl.training`` is imported); the run directory gets ``dog.pt``,
``sheep.pt``, ``results.json``, ``selfplay_curve.png`` and CSV logs.
"""

import hydra

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.selfplay import main


@hydra.main(config_path=str(config_dir()), config_name="selfplay", version_base="1.3")
def run(cfg):
    main(cfg)


if __name__ == "__main__":
    run()
