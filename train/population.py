"""Train the populations a spec file lists: many runs of one algorithm in one process.

    python train/population.py spec=populations.json [device=cuda]
    python train/population.py -m hydra/launcher=local hydra.launcher.n_jobs=2 spec=a.json,b.json
    dogsheep train population spec=...   # the same, installed

A spec is JSON, ``{"populations": [{"name", "state_dir", "members": [run config, ...]}]}``;
``train/reproduce.py`` writes one per process. A population of ``"kind": "imitation"`` lists
imitation runs' configs (``train/imitation.py``'s), trained one after another. Each member writes its own
``results.json``, ``checkpoint.pt`` and learning curve in its run directory, as a
standalone run does (``docs/population.md``).
"""

import hydra

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.population import main


@hydra.main(config_path=str(config_dir()), config_name="population", version_base="1.3")
def run(cfg):
    main(cfg)


if __name__ == "__main__":
    run()
