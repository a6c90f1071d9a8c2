"""The names of the files a run directory holds, in one place that imports nothing.

Training writes these files and the report, ``ship`` and the command line read
them; the readers take the names from here, so they need neither torch nor
TorchRL (whose collectors cost seconds to import) to find a run's results.

A training run (``train/dqn.py``, ``train/ddpg.py``, a population's member):
``checkpoint.pt``, ``results.json``, ``learning_curve.png`` and the ``logs``
folder. A self-play run: the learned ``dog.pt`` and ``sheep.pt`` beside its
``results.json``, and ``selfplay_curve.png``. A population's folder
(``state_dir``): ``population.pt``, the state a killed population resumes from.
"""

CHECKPOINT = "checkpoint.pt"
RESULTS = "results.json"
CURVE = "learning_curve.png"
LOG_DIR = "logs"

DOG_CHECKPOINT = "dog.pt"
SHEEP_CHECKPOINT = "sheep.pt"
SELFPLAY_CURVE = "selfplay_curve.png"

POPULATION_STATE = "population.pt"
