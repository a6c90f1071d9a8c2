"""Training: the learning core and its two drivers.

The learning core, one module per idea:

* :mod:`.networks`: stacked MLPs (``M`` members computed as one; autograd's gradients);
* :mod:`.dqn`, :mod:`.ddpg`: each algorithm once, as a loss (DDPG's with TD3's options);
* :mod:`.optim`: the per-member clip, ``torch.optim.Adam`` per member, the soft target update;
* :mod:`.replay`: the members' replay memories and n-step returns;
* :mod:`.learner`: one side's learner (networks, exploration, replay, the update).

Its drivers:

* :mod:`.run_loop`: the one run loop over the batched env, for one run or many, with one
  learning side (:mod:`.population`, the sheep against eq. 11: what ``train/dqn.py`` and
  ``train/ddpg.py`` run) or two (:mod:`.selfplay`, a learning dog against a learning
  sheep); ``trainer=population``, the default;
* :mod:`.loop` over :mod:`.collector`: TorchRL's ``Collector`` over the PettingZoo env
  (``trainer=collector``; self-play's :mod:`.selfplay_collector`), feeding the same learner.

Self-play's roles and seeds are :mod:`.selfplay_roles`', its grading :mod:`.selfplay_grading`'.

Around them: :mod:`.config` (the run's config, checked before anything is built),
:mod:`.envs` (the TorchRL env), :mod:`.models` (the paper's 3-layer MLPs as plain
networks, the checkpoints' format), :mod:`.dog`, :mod:`.learned`, :mod:`.checkpoint`
(trained policies as plain callables, checkpoints), :mod:`.run_base` (what every run
shares), :mod:`.plot` (the learning curve), :mod:`.allocator` (freed memory kept for the
next step's tensors).
"""

from .checkpoint import CheckpointError, evaluate_checkpoint, load_policy, read_checkpoint
from .config import PAPER_MODELS, resolve_config
from .dog import dog_module, make_dog_policy
from .envs import make_env
from .learned import LearnedDog, LearnedPolicy, LearnedSheep
from .learner import StackedLearner
from .loop import TrainingRun, main, summary, train

__all__ = [
    "CheckpointError", "LearnedDog", "LearnedPolicy", "LearnedSheep", "PAPER_MODELS", "StackedLearner",
    "TrainingRun", "dog_module", "evaluate_checkpoint", "load_policy", "main", "make_dog_policy", "make_env",
    "read_checkpoint", "resolve_config", "summary", "train",
]
