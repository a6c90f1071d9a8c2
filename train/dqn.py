"""Train the paper's DQN sheep (or DQN-T, DQN-A) against the scripted dog and grade it.

    python train/dqn.py [model=dqn|dqn_t|dqn_a] [seed=N] [env.speed_ratio=X] [key=value ...]

The config is ``configs/dqn.yaml``; the run directory gets ``results.json``,
``checkpoint.pt``, ``learning_curve.png`` and CSV logs.
"""

import hydra

from dogsheep_marl.training import main


@hydra.main(config_path="../configs", config_name="dqn", version_base="1.3")
def run(cfg):
    main(cfg)


if __name__ == "__main__":
    run()
