"""The one-command reproduction of the paper's experiments (``train/reproduce.py``).

One job per module:

* :mod:`.preset`: the presets in ``configs/reproduce/`` (smoke, quick, paper), checked;
* :mod:`.sweep`: the training runs a preset needs, as Hydra multirun commands;
* :mod:`.launch`: the multirun run as a process group that ends with the reproduction;
* :mod:`.progress`: a line per run as it finishes, the runs done and the time left;
* :mod:`.evaluations`: the large evaluations of every run and of the baselines and oracles;
* :mod:`.collect`: every run's results in one table (CSV) and the statistics over seeds;
* :mod:`.figures`: Table 2 / Fig. 6, Fig. 7, Fig. 8 and Fig. 2 as PNGs;
* :mod:`.claims`: the paper's claims held against the numbers;
* :mod:`.report`: ``results/<name>/report.md``;
* :mod:`.ship`: the small policy-only checkpoints a report ships in ``<out>/checkpoints/``.
"""
