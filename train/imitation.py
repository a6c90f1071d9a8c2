"""Imitate the oracle (behaviour cloning or DAgger) with an RL learner's policy network and grade it.

    python train/imitation.py [imitation.method=bc|dagger] [env.sheep_action=...] [env.speed_ratio=X] [key=value ...]

Not RL: the network is told the oracle's action at every state of its dataset, so its
grade is the representational ceiling of its architecture (docs/training.md, *Imitation
of the oracle*). The config is ``configs/imitation.yaml`` on the schemas' defaults
(``dogsheep_marl/training/imitation.py``); the run directory gets ``results.json`` and
``checkpoint.pt`` (``dogsheep evaluate --sheep checkpoint:PATH`` reads it).
"""

import hydra

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.imitation import main  # registers schema/imitation in the ConfigStore


@hydra.main(config_path=str(config_dir()), config_name="imitation", version_base="1.3")
def run(cfg):
    main(cfg)


if __name__ == "__main__":
    run()
