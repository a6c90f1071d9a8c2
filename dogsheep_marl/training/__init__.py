"""Training sheep with TorchRL against the scripted dog: the paper's DQN and DDPG models.

The building blocks, each in its own module:

* :mod:`.config`: the run's config, checked before anything is built;
* :mod:`.envs`: the TorchRL env (``PettingZooWrapper`` or the batched env) and its snapshot;
* :mod:`.models`: the paper's 3-layer MLPs;
* :mod:`.learners`: one agent group's DQN or DDPG learner;
* :mod:`.dog`: any dog policy as the collector's dog module;
* :mod:`.learned`, :mod:`.checkpoint`: trained policies as plain callables, checkpoints;
* :mod:`.loop`: the training run (graded by :mod:`dogsheep_marl.grading`); :mod:`.plot`, :mod:`.logs`: its outputs.

The entry scripts ``train/dqn.py`` and ``train/ddpg.py`` call :func:`main` with
the config Hydra composes from ``configs/``.
"""

from .checkpoint import CheckpointError, evaluate_checkpoint, load_policy, read_checkpoint
from .config import PAPER_MODELS, resolve_config
from .dog import dog_module, make_dog_policy
from .envs import make_env
from .learned import LearnedDog, LearnedPolicy, LearnedSheep
from .learners import DDPGLearner, DQNLearner, GroupLearner, make_learner
from .loop import TrainingRun, main, summary, train

__all__ = [
    "CheckpointError", "DDPGLearner", "DQNLearner", "GroupLearner", "LearnedDog", "LearnedPolicy",
    "LearnedSheep", "PAPER_MODELS", "TrainingRun", "dog_module", "evaluate_checkpoint", "load_policy",
    "main", "make_dog_policy", "make_env", "make_learner", "read_checkpoint", "resolve_config",
    "summary", "train",
]
