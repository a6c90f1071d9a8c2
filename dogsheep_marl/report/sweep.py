"""The training runs a preset needs, trained as populations and launched as one Hydra multirun.

Every run is what ``train/dqn.py`` or ``train/ddpg.py`` would train with one
model, seed and speed ratio, in ``<runs>/<model>/eta<η>/seed<seed>`` (the
training config's own layout under a preset's folder). The runs are trained
as *populations* (:mod:`dogsheep_marl.training.population`): the runs of one
algorithm and action set (DQN and DQN-T; DQN-A; DDPG and DDPG-T), every seed
and speed ratio, step together in one process. :func:`packs` spreads the
games (a population's runs at one speed ratio) over ``n_jobs`` processes,
balancing an estimate of their cost, and each process trains its share of
each population as one population,
and each process is one job of a Hydra ``--multirun`` of ``train/population.py``
(the package's own copy, :func:`dogsheep_marl.resources.train_script`, run
by the current Python from the current directory), launched by the preset's
launcher (``configs/hydra/launcher/``: ``local``, Hydra's joblib launcher with
``n_jobs`` processes; ``slurm``, its submitit launcher on a SLURM cluster;
``submitit_local``, the same submitit launcher code with submitit's local
executor, one process per job on this machine: how the cluster path is tested
without a cluster). The members' configs are composed here and written, with
``resume=true``, into one spec file per job in ``<runs>/populations/``: a
finished run is skipped (its saved results are printed) and a killed
population continues from its last checkpoint, so a killed reproduction is
resumed by running the same command again.

An algorithm table's preset (:mod:`.algorithm_preset`) plans its learner rows the same way
(a row's model config and overrides: :func:`model_config`), and its imitation rows as
populations of ``kind: imitation`` (each run trained alone, one after another, by
``train/population.py``: :func:`dogsheep_marl.training.imitation.train_or_skip`), packed
with the others by their cost.
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

from ..resources import config_dir, train_script
from ..training.config import population_learner
from . import algorithm_preset

SAFE_PATH = re.compile(r"[\w/.\-]+")  # characters Hydra's override grammar takes unquoted


@dataclass(frozen=True)
class Sweep:
    """Every combination of some models, seeds and speed ratios of one algorithm (the preset's plan)."""

    algorithm: str
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    speed_ratios: tuple[float, ...]

    def runs(self) -> list[tuple[str, float, int]]:
        return [(m, eta, s) for s in self.seeds for m in self.models for eta in self.speed_ratios]


COST_EPISODES = 1_500  # the episodes the cost model's frames are counted at (the paper's budget)
# By algorithm: frames per unit of η for 1,500 episodes; CPU seconds per step of a population
# once it learns, its fixed part and its part per member. Frames: DQN about 10,700 η, DDPG about
# 17,000 η (paper-budget runs); SAC's and PPO's from the algorithm table's reduced run
# (docs/algorithms.md). Seconds: benchmarks/algorithm_costs.py, the CPU time of one process at 7
# and 21 members on this project's 2-core machine, less the steps before learning_starts
# (docs/algorithms.md); DDPG's are TD3's, the larger (twin critics; DDPG's: 4.0 ms + 0.79 ms).
COST_MODEL = {"dqn": (14_800, 2.7e-3, 0.05e-3), "ddpg": (18_300, 4.2e-3, 0.93e-3), "sac": (15_500, 1.4e-3, 1.82e-3),
              "ppo": (10_600, 1.66e-3, 0.025e-3), "ppo_continuous": (15_800, 1.0e-3, 0.08e-3)}
# By row (a run's model name), where the algorithm's constants above misjudge it, calibrated on the
# full algorithm table (results/algorithms, 385 runs, 2026-12-21 00:12-00:42 UTC at a905d7d; docs/algorithms.md):
# a member's frames per unit of η for 1,500 episodes (its runs.csv: mean train_frames per episode and
# unit of η, times 1,500) and a factor on the training part (the populations' measured wall seconds,
# less their grades and cold solves as modelled, over the model's training part with those frames).
ROW_COSTS = {"dqn": (10_700, 1.51), "dqn_181": (17_300, 2.41), "ddpg": (17_800, 1.97), "td3": (19_900, 1.88),
             "sac": (14_600, 1.25), "ppo": (10_350, 0.99), "ppo_continuous": (13_600, 0.78)}
GRADE_SECONDS = 2.5  # CPU seconds per run for its periodic validations and final grade (the algorithm table's)
IMITATION_COST = {"bc": 3.0, "dagger": 4.5}  # CPU seconds per imitation run (its plays, fits and grade)
# An imitation row of a recipe of its own (its ``config``): CPU seconds per run, each run a population of its own.
RECIPE_COST = {"imitation_knife_edge": 360.0}
# CPU seconds of a cold solve of the oracle of an action set (its first grade at a speed ratio pays it;
# later ones read the cache), at η = 2 and 4.5, between and beyond them a power of η
# (analysis.oracle.solve, this machine, docs/algorithms.md). The 181-deflection set's is the largest.
ORACLE_SOLVE = {"attenuated": (0.4, 1.9), "fixed": (0.4, 1.9), "continuous": (5.5, 20.3), "discrete": (16.5, 76.4)}


def solve_seconds(action_set: str, speed_ratio: float) -> float:
    """The estimated CPU seconds of a cold oracle solve (:data:`ORACLE_SOLVE`)."""
    at2, at45 = ORACLE_SOLVE[action_set]
    return at2 * (speed_ratio / 2.0) ** (math.log(at45 / at2) / math.log(2.25))


@dataclass
class PopulationPlan:
    """The runs one population trains: one algorithm and action set (``kind`` ``population``),
    or imitation runs of one row (``kind`` ``imitation``, :mod:`.algorithm_preset`: each
    a run of its own, trained one after another in the population's process)."""

    name: str
    algorithm: str
    runs: list  # (model, speed ratio, seed)
    episodes: int = COST_EPISODES  # its members' training episodes (the longest's)
    kind: str = "population"
    action_set: str = ""  # with solves: its games pay the oracle's cold solves of this set
    solves: bool = False  # the first population of its action set in the plan
    recipe: str = "imitation"  # an imitation row's config (RECIPE_COST: one of its own)
    stage: int = 0  # 1: a learner row started from an imitation row's networks, trained after them

    @property
    def cost(self) -> float:
        """An estimate of its training seconds on one core: its members step together
        until the slowest is done (episodes lengthen with η), a step costs a fixed part,
        and each member's frames a part per member (DDPG updates two networks) until it
        is done; the frames scale with the episodes; each run's grade adds its seconds,
        and the first population of an action set the oracle's cold solves at its speed
        ratios. An imitation run costs its method's seconds. The constants were measured on this
        project's 2-core machine (:data:`COST_MODEL`)."""
        if not self.runs:
            return 0.0
        if self.solves:
            return replace(self, solves=False).cost + sum(solve_seconds(self.action_set, eta)
                                                          for eta in {eta for _, eta, _ in self.runs})
        if self.kind == "imitation":
            return len(self.runs) * RECIPE_COST.get(self.recipe, IMITATION_COST[self.algorithm])
        frames, step, per_member = COST_MODEL[self.algorithm]
        frames, factor = ROW_COSTS.get(self.runs[0][0], (frames, 1.0))  # one row's runs, of one config
        scale = frames * self.episodes / COST_EPISODES  # a member's frames per unit of η
        etas = [eta for _, eta, _ in self.runs]  # a finished member stops costing (run_loop's compaction)
        return factor * scale * (max(etas) * step + sum(etas) * per_member) + GRADE_SECONDS * len(self.runs)


def run_dir(runs: Path, model: str, speed_ratio: float, seed: int) -> Path:
    """Where a run lives: the training config's ``${model.name}/eta${env.speed_ratio}/seed${seed}``."""
    return Path(runs) / model / f"eta{float(speed_ratio)!r}" / f"seed{seed}"


@lru_cache(maxsize=None)
def model_algorithm(model: str) -> str:
    """The algorithm of the model config ``configs/model/<model>.yaml`` (``dqn`` for DQN,
    DQN-T, DQN-A and ``dqn_fine``; ``ddpg`` for DDPG, DDPG-T and ``td3``), as Hydra composes
    it: which training script's config its runs compose and which overrides of the preset
    they take. Read from the config, so a new model config needs no list here."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        # dqn.yaml and ddpg.yaml differ only in their default model, which this replaces.
        return str(compose(config_name="dqn", overrides=[f"model={model}"]).model.algorithm)


def _by_algorithm(models) -> dict[str, tuple[str, ...]]:
    groups: dict[str, list[str]] = {}
    for m in models:
        groups.setdefault(model_algorithm(m), []).append(m)
    return {alg: tuple(ms) for alg, ms in groups.items()}


def planned_sweeps(preset: dict) -> list[Sweep]:
    """The sweeps of a preset, in launch order, each run in exactly one of them
    (an algorithm table's: one per learner row, :mod:`.algorithm_preset`)."""
    if algorithm_preset.is_algorithms(preset):
        return [Sweep(model_algorithm(algorithm_preset.learner(preset, name)[0]), (name,), tuple(preset["seeds"]),
                      tuple(preset["speed_ratios"])) for name in preset["learners"]]
    table, fig8 = preset["table"], preset["improvement"]
    sweeps = [Sweep(alg, models, (seed,), (table["speed_ratio"],))
              for seed in table["seeds"] for alg, models in _by_algorithm(table["models"]).items()]
    planned = {run for sweep in sweeps for run in sweep.runs()}
    for seed in fig8["seeds"]:
        for alg, models in _by_algorithm(fig8["models"]).items():
            etas = tuple(eta for eta in fig8["speed_ratios"] if any((m, eta, seed) not in planned for m in models))
            if etas:
                sweeps.append(Sweep(alg, models, (seed,), etas))
                planned.update(sweeps[-1].runs())
    return sweeps


def planned_runs(preset: dict) -> list[tuple[str, float, int]]:
    """Every ``(model, speed ratio, seed)`` the preset trains, in launch order (a self-play
    preset's: ``(run folder, speed ratio, seed)``, :mod:`.selfplay_preset`)."""
    from . import selfplay_preset

    if selfplay_preset.is_selfplay(preset):
        return selfplay_preset.planned_runs(preset)
    return [run for sweep in planned_sweeps(preset) for run in sweep.runs()]


def run_overrides(preset: dict, algorithm: str, runs: Path) -> list[str]:
    """The Hydra overrides every run of a preset's ``algorithm`` shares (its
    model, seed and speed ratio are added per run or swept)."""
    runs = Path(runs).resolve()
    if not SAFE_PATH.fullmatch(str(runs)):
        raise ValueError(f"invalid runs folder {str(runs)!r}: Hydra overrides need a path of letters, digits and _ . - /")
    return [f"run_dir={runs}/${{model.name}}/eta${{env.speed_ratio}}/seed${{seed}}", "resume=true",
            *preset["training"]["common"], *preset["training"].get(algorithm, [])]


def model_config(preset: dict, model: str) -> tuple[str, list[str]]:
    """The model config a run of ``model`` composes (``configs/model/<config>.yaml``) and the
    overrides of its own: the model itself, or an algorithm table's learner row's."""
    if algorithm_preset.is_algorithms(preset):
        return algorithm_preset.learner(preset, model)
    return model, []


def member_config(preset: dict, runs: Path, model: str, speed_ratio: float, seed: int) -> dict:
    """A run's resolved config, as its training script composes it (plain containers)."""
    from .compose import run_config

    config, own = model_config(preset, model)
    start = algorithm_preset.start_from(preset, model) if algorithm_preset.is_algorithms(preset) else None
    if start is not None:  # the imitation row's run of this game and seed starts the actor
        own = [*own, f"model.init_actor=checkpoint:{run_dir(Path(runs).resolve(), start, speed_ratio, seed)}/checkpoint.pt"]
    algorithm = model_algorithm(config)
    # A row's own overrides come first: the preset's (a reduced preset's budget) win over them.
    overrides = [f"model={config}", *own, *run_overrides(preset, algorithm, runs)]
    # dqn.yaml and ddpg.yaml differ only in their default model (which model= replaces); an
    # algorithm without a script of its own (sac, ppo) composes dqn.yaml's.
    primary = algorithm if (config_dir() / f"{algorithm}.yaml").is_file() else "dqn"
    return run_config(primary, overrides, {"seed": seed, "env.speed_ratio": speed_ratio})


def _population_key(preset: dict, model: str) -> tuple[tuple[str, str, str], int]:
    """What the runs of one population share, read from the config a run of ``model``
    composes: its algorithm, its action set (``env.sheep_action``) and its learner config
    (its ``model`` section, the name left out) as a key: models whose configs differ
    (DDPG-T's pre-activation penalty, docs/training.md) train apart. And its training
    episodes (``budget.train_episodes``)."""
    cfg = member_config(preset, Path("runs"), model, 2.0, 0)
    return ((cfg["model"]["algorithm"], cfg["env"]["sheep_action"],
             json.dumps(population_learner(cfg["model"]), sort_keys=True)), cfg["budget"]["train_episodes"])


def planned_populations(preset: dict) -> list[PopulationPlan]:
    """The preset's runs grouped into populations, one per algorithm, action set and
    learner config, in launch order. A population is named ``<algorithm>-<action set>``,
    and ``-<model>`` after it where an earlier one has that name. A self-play preset's: one
    population per run folder (:func:`.selfplay_preset.planned_populations`)."""
    from . import selfplay_preset

    if selfplay_preset.is_selfplay(preset):
        return selfplay_preset.planned_populations(preset)
    pops: dict[tuple[str, str, str], PopulationPlan] = {}
    keys: dict[str, tuple[tuple[str, str, str], int]] = {}
    started = []  # learner rows started from an imitation row's networks: a population per run, after
    for model, eta, seed in planned_runs(preset):
        if algorithm_preset.is_algorithms(preset) and algorithm_preset.start_from(preset, model) is not None:
            started.append((model, eta, seed))
            continue
        if model not in keys:
            keys[model] = _population_key(preset, model)
        key, episodes = keys[model]
        algorithm, action_set, _ = key
        if key not in pops:
            name = f"{algorithm}-{action_set}"
            if any(pop.name == name for pop in pops.values()):
                name = f"{name}-{model}"
            first = not any(pop.action_set == action_set for pop in pops.values())
            pops[key] = PopulationPlan(name, algorithm, [], episodes, action_set=action_set, solves=first)
        pops[key].runs.append((model, eta, seed))
        pops[key].episodes = max(pops[key].episodes, episodes)
    plans = list(pops.values())
    if algorithm_preset.is_algorithms(preset):  # each imitation row's runs, one after another
        for name, row in preset["imitation"].items():
            runs = [run for run in algorithm_preset.planned_imitation(preset) if run[0] == name]
            recipe = row.get("config", "imitation")
            if recipe == "imitation":
                plans.append(PopulationPlan(f"imitation-{name}", row["method"], runs, kind="imitation"))
            else:  # minutes a run: one population each, so that the processes share them
                plans += [PopulationPlan(f"imitation-{name}-eta{eta!r}-seed{seed}", row["method"], [(name, eta, seed)],
                                         kind="imitation", recipe=recipe) for _, eta, seed in runs]
    for model, eta, seed in started:  # each run's init_actor is its own: members of one population share one
        (algorithm, action_set, _), episodes = _population_key(preset, model)
        plans.append(PopulationPlan(f"{algorithm}-{action_set}-{model}-eta{eta!r}-seed{seed}", algorithm,
                                    [(model, eta, seed)], episodes, action_set=action_set, stage=1))
    return plans


def stages(plans: list[PopulationPlan]) -> list[int]:
    """The stages of a plan, in order: a stage's populations train once the earlier stages' are done."""
    return sorted({pop.stage for pop in plans})


def packs(populations: list[PopulationPlan], n_jobs: int) -> list[list[PopulationPlan]]:
    """The runs spread over at most ``n_jobs`` processes, balancing their estimated
    time (:attr:`PopulationPlan.cost`). The unit placed is a *game*: the runs of one
    population at one speed ratio (its seeds), so the plays every run of a game
    shares in its grade (the oracle's, the baselines') are played in one process.
    Games go, costliest first, to the process whose estimated time grows least.
    In each process, the runs of one population form one population again (named
    ``<population>.<process>`` where it was split)."""
    games = []
    for pop in populations:
        by_eta: dict[float, list] = {}
        for i, run in enumerate(pop.runs):
            by_eta.setdefault(run[1], []).append((i, run))
        games += [(pop, runs) for runs in by_eta.values()]

    def plans(job, j=None):
        out = []
        for pop in populations:
            mine = [run for _, run in sorted((x for game in job if game[0] is pop for x in game[1]), key=lambda x: x[0])]
            if mine:
                name = pop.name if j is None or len(mine) == len(pop.runs) else f"{pop.name}.{j}"
                out.append(replace(pop, name=name, runs=mine))
        return out

    def seconds(job):
        return sum(plan.cost for plan in plans(job))

    single = lambda game: replace(game[0], runs=[r for _, r in game[1]]).cost  # noqa: E731
    jobs: list[list] = [[] for _ in range(max(1, min(n_jobs, len(games))))]
    for game in sorted(games, key=lambda game: -single(game)):
        j = min(range(len(jobs)), key=lambda j: (seconds(jobs[j] + [game]), j))
        jobs[j].append(game)
    return [plans(job, j) for j, job in enumerate(jobs) if job]


def write_specs(preset: dict, runs: Path, stage: int = 0) -> list[Path]:
    """One spec file per process (``train/population.py``) in ``<runs>/populations/``, for the
    populations of ``stage`` (:func:`stages`; a later stage's files are ``stage<k>-job<j>.json``)."""
    from ..atomic import write_json

    from . import pinning

    folder = Path(runs).resolve() / "populations"
    paths = []
    plans = [pop for pop in planned_populations(preset) if pop.stage == stage]
    if preset.get("populations"):  # pinned: the members of each population as the preset lists them
        jobs = pinning.spread(pinning.pinned_populations(preset, plans), preset["n_jobs"])
    else:
        jobs = packs(plans, preset["n_jobs"])
    for j, job in enumerate(jobs):
        spec = {"populations": [_spec_entry(preset, runs, folder, pop) for pop in job]}
        paths.append(folder / (f"job{j}.json" if stage == 0 else f"stage{stage}-job{j}.json"))
        write_json(paths[-1], spec)
    return paths


def _spec_entry(preset: dict, runs: Path, folder: Path, pop: PopulationPlan) -> dict:
    """A population of a spec file: its members' resolved configs (an imitation row's: ``kind: imitation``)."""
    if pop.kind == "selfplay":
        from .selfplay_preset import member_config as selfplay_member

        return {"name": pop.name, "state_dir": str(folder / pop.name), "kind": "selfplay",
                "members": [selfplay_member(preset, runs, *run) for run in pop.runs]}
    if pop.kind == "imitation":
        return {"name": pop.name, "state_dir": str(folder / pop.name), "kind": "imitation", "recipe": pop.recipe,
                "members": [algorithm_preset.imitation_config(preset, runs, *run) for run in pop.runs]}
    return {"name": pop.name, "state_dir": str(folder / pop.name),
            "members": [member_config(preset, runs, *run) for run in pop.runs]}


def command(specs: list[Path], preset: dict, runs: Path) -> list[str]:
    """The ``python train/population.py --multirun ...`` command line that trains the spec files
    (the script is the package's own, :func:`~dogsheep_marl.resources.train_script`)."""
    for spec in specs:
        if not SAFE_PATH.fullmatch(str(spec)):
            raise ValueError(f"invalid runs folder {str(spec)!r}: Hydra overrides need a path of letters, digits and _ . - /")
    launcher = [f"hydra/launcher={preset['launcher']}"]
    if preset["launcher"] == "local":
        launcher.append(f"hydra.launcher.n_jobs={preset['n_jobs']}")
    return [
        sys.executable, str(train_script("population")), "--multirun", *launcher,
        f"hydra.sweep.dir={Path(runs).resolve()}", "progress_bar=false", "spec=" + ",".join(str(s) for s in specs),
    ]


def run_sweeps(preset: dict, runs: Path, bar: bool | None = None) -> list[dict]:
    """Train every run of a preset (one multirun of populations per stage, :func:`stages`);
    returns each multirun's command and wall time.
    A line is printed per run as it finishes, with the runs done and the time left, and on a
    terminal (or with ``bar``) a progress bar across populations (:mod:`.progress`). A failed
    multirun raises ``RuntimeError`` naming its command; a SIGTERM or SIGINT ends it, workers
    included, and raises :class:`.launch.Stopped` (:mod:`.launch`)."""
    return [_run_stage(preset, runs, stage, bar) for stage in stages(planned_populations(preset))]


def _run_stage(preset: dict, runs: Path, stage: int, bar: bool | None) -> dict:
    """One stage's multirun (:func:`run_sweeps`)."""
    from . import launch, progress

    specs = write_specs(preset, runs, stage)
    cmd = command(specs, preset, runs)
    print("+ " + " ".join(cmd[1:]), flush=True)
    start = time.perf_counter()
    watch = progress.Watch(progress.read_jobs(specs))
    if watch.done:
        print(f"{len(watch.done)}/{watch.total} runs already finished", flush=True)
    printer = progress.Printer(watch, bar)
    try:
        returncode = launch.run(cmd, printer)
    finally:
        printer.close()
    if returncode:
        raise RuntimeError(f"training failed (exit {returncode}): {' '.join(cmd)}")
    shown = ["python", "train/population.py", *cmd[2:]]  # the script as the checkout names it
    timing = {"command": " ".join(shown).replace(str(Path.cwd()) + "/", ""),
              "runs": watch.total, "processes": len(specs),
              "populations": [pop["name"] for spec in specs for pop in json.loads(spec.read_text())["populations"]],
              "wall_seconds": time.perf_counter() - start}
    print(f"{timing['runs']} run(s) in {len(specs)} process(es) took {timing['wall_seconds']:.0f} s", flush=True)
    return timing
