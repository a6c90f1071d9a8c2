"""Train the paper's DQN sheep (or DQN-T, DQN-A) against the scripted dog and grade it.

    python train/dqn.py [model=dqn|dqn_t|dqn_a] [seed=N] [env.speed_ratio=X] [key=value ...]
    dogsheep train dqn ...    # the same, installed (pip install .), from any folder

The config is ``configs/dqn.yaml`` on the schemas' defaults (``dogsheep_marl/training/schema.py``,
in Hydra's ConfigStore once ``dogsheep_marl.training`` is imported); the run directory gets ``results.json``,
``checkpoint.pt``, ``learning_curve.png`` and CSV logs.
"""

import hydra

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training import main


@hydra.main(config_path=str(config_dir()), config_name="dqn", version_base="1.3")
def run(cfg):
    main(cfg)


if __name__ == "__main__":
    run()
