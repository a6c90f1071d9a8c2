"""The self-play reproduction's preset (``configs/reproduce/selfplay.yaml``, ``kind: selfplay``), checked once, and its plan.

It names the *pairs* of the table (a pair is a run folder's name with the sheep's model
config of ``configs/model/``, the dog's of ``configs/dog_model/`` and their overrides),
trained at every speed ratio and seed of ``table``; the *schemes* compared at one speed
ratio for one pair (each a list of ``selfplay.*`` overrides; the table trains with
``table.scheme``, so its runs are that scheme's); the speed ratios of *cross-play*; and
the *fixed-deflection* experiment (a learned dog against a learning sheep of the fixed
±π/4 set). Every run is a ``train/selfplay.py`` run in ``<runs>/<folder>/eta<η>/seed<s>``
(a scheme's: folder ``<pair>-<scheme>``), trained as self-play populations
(:class:`~dogsheep_marl.training.selfplay.SelfPlayPopulation`, seeds and speed ratios
stacked). A bad key or value is refused naming it and what is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..resources import config_dir
from . import preset as presets
from .algorithm_preset import ROW_NAME, check_overrides
from .sweep import COST_MODEL, SAFE_PATH, PopulationPlan, run_dir, solve_seconds

KIND = "selfplay"
KEYS = {
    "": ("name", "kind", "table", "schemes", "crossplay", "fixed_deflection", "training", "ship_checkpoints",
         "n_jobs", "launcher"),
    "table": ("speed_ratios", "seeds", "scheme", "pairs", "dog_target"),
    "schemes": ("speed_ratio", "pair", "seeds", "schemes", "overrides"),
    "crossplay": ("speed_ratios", "episodes", "seed"),
    "fixed_deflection": ("speed_ratio", "seeds", "model", "dog_model", "overrides", "target"),
    "training": ("common",),
}
PAIR_KEYS = ("model", "dog_model", "overrides", "sheep_target")
FIXED = "fixed"  # the fixed-deflection experiment's sheep action set


def is_selfplay(preset: dict) -> bool:
    """Whether ``preset`` is the self-play reproduction's (``kind: selfplay``)."""
    return preset.get("kind") == KIND


def dog_models() -> list[str]:
    """The dog model configs a pair may name (``configs/dog_model/``)."""
    return sorted(p.stem for p in (config_dir() / "dog_model").glob("*.yaml"))


def _check_name(key: str, name):
    if not isinstance(name, str) or not ROW_NAME.fullmatch(name):
        presets.refuse(key, name, "must be a run folder's name: a letter, then letters, digits, _ or -")


def _check_models(key: str, row: dict):
    presets.check_model(f"{key}.model", row["model"])
    if row["dog_model"] not in dog_models():
        presets.refuse(f"{key}.dog_model", row["dog_model"], f"must name a dog model config of configs/dog_model/, "
                      f"from {dog_models()}")
    check_overrides(f"{key}.overrides", row["overrides"])


def _check_points(key: str, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 100:
        presets.refuse(key, v, "must be a number of escape points in [0, 100]")


def _section(preset: dict, name: str) -> dict:
    if not isinstance(preset[name], dict):
        presets.refuse(name, preset[name], "must be a mapping")
    presets.check_keys_of(preset[name], KEYS[name], name)
    return preset[name]


def check(preset: dict) -> dict:
    """Check a self-play preset; returns it with speed ratios as floats. ``populations``
    (optional) pins which runs train together, as games ``folder@speed_ratio`` (:mod:`.pinning`)."""
    pins = preset.pop("populations", None)
    presets.check_keys_of(preset, KEYS[""], "")
    table, schemes, cross, fixed, training = (_section(preset, k) for k in KEYS if k)
    if not isinstance(preset["name"], str) or not preset["name"] or "/" in preset["name"]:
        presets.refuse("name", preset["name"], "must be a non-empty name without '/'")
    presets.check_list("table.speed_ratios", table["speed_ratios"], presets.check_ratio)
    table["speed_ratios"] = [float(v) for v in table["speed_ratios"]]
    presets.check_list("table.seeds", table["seeds"], presets.check_seed)
    if not isinstance(table["pairs"], dict) or not table["pairs"]:
        presets.refuse("table.pairs", table["pairs"], "must be a mapping of pair name -> pair (at least one)")
    for name, row in table["pairs"].items():
        _check_name("table.pairs", name)
        if not isinstance(row, dict):
            presets.refuse(f"table.pairs.{name}", row, f"must be a mapping with keys {list(PAIR_KEYS)}")
        presets.check_keys_of(row, PAIR_KEYS, f"table.pairs.{name}")
        _check_models(f"table.pairs.{name}", row)
        _check_points(f"table.pairs.{name}.sheep_target", row["sheep_target"])
    _check_points("table.dog_target", table["dog_target"])
    presets.check_ratio("schemes.speed_ratio", schemes["speed_ratio"])
    schemes["speed_ratio"] = float(schemes["speed_ratio"])
    if schemes["pair"] not in table["pairs"]:
        presets.refuse("schemes.pair", schemes["pair"], f"must be a pair of the table, from {list(table['pairs'])}")
    presets.check_list("schemes.seeds", schemes["seeds"], presets.check_seed)
    if not isinstance(schemes["schemes"], dict) or not schemes["schemes"]:
        presets.refuse("schemes.schemes", schemes["schemes"], "must be a mapping of scheme name -> overrides")
    for name, overrides in schemes["schemes"].items():
        _check_name("schemes.schemes", name)
        check_overrides(f"schemes.schemes.{name}", overrides)
    check_overrides("schemes.overrides", schemes["overrides"])
    if table["scheme"] not in schemes["schemes"]:
        presets.refuse("table.scheme", table["scheme"], f"must be a scheme of schemes.schemes, from "
                      f"{list(schemes['schemes'])}")
    presets.check_list("crossplay.speed_ratios", cross["speed_ratios"], presets.check_ratio)
    cross["speed_ratios"] = [float(v) for v in cross["speed_ratios"]]
    outside = [v for v in cross["speed_ratios"] if v not in table["speed_ratios"]]
    if outside:
        presets.refuse("crossplay.speed_ratios", outside, f"must be speed ratios of the table, from {table['speed_ratios']}")
    if not presets.is_int(cross["episodes"], 1):
        presets.refuse("crossplay.episodes", cross["episodes"], "must be an integer >= 1")
    presets.check_seed("crossplay.seed", cross["seed"])
    presets.check_ratio("fixed_deflection.speed_ratio", fixed["speed_ratio"])
    fixed["speed_ratio"] = float(fixed["speed_ratio"])
    presets.check_list("fixed_deflection.seeds", fixed["seeds"], presets.check_seed)
    _check_models("fixed_deflection", fixed)
    t = fixed["target"]
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < 1:
        presets.refuse("fixed_deflection.target", t, "must be an escape probability in (0, 1)")
    check_overrides("training.common", training["common"])
    presets.check_run_keys(preset)
    return presets.check_pinned(preset, pins)


# -- the plan -------------------------------------------------------------------------------------
def scheme_folder(preset: dict, scheme: str) -> str:
    """The run folder of a scheme's runs: the pair's own for the table's scheme, else ``<pair>-<scheme>``."""
    pair = preset["schemes"]["pair"]
    return pair if scheme == preset["table"]["scheme"] else f"{pair}-{scheme}"


def fixed_folder(preset: dict) -> str:
    """``<model>-vs-<dog_model>_dog-fixed`` (the fixed-deflection runs' folder, named as
    ``train/selfplay.py`` names a pair's: the dog model configs are named ``<config>_dog``)."""
    f = preset["fixed_deflection"]
    return f"{f['model']}-vs-{f['dog_model']}_dog-{FIXED}"


def folders(preset: dict) -> dict[str, dict]:
    """Every run folder → ``{"model", "dog_model", "overrides", "part"}`` (part: ``table``,
    ``scheme``, ``fixed_deflection``), in launch order."""
    table, schemes = preset["table"], preset["schemes"]
    out = {}
    for name, row in table["pairs"].items():
        own = schemes["schemes"][table["scheme"]]
        out[name] = {"model": row["model"], "dog_model": row["dog_model"], "overrides": [*row["overrides"], *own],
                     "part": "table"}
    pair = table["pairs"][schemes["pair"]]
    for scheme, own in schemes["schemes"].items():
        folder = scheme_folder(preset, scheme)
        if folder not in out:
            out[folder] = {"model": pair["model"], "dog_model": pair["dog_model"],
                           "overrides": [*pair["overrides"], *own], "part": "scheme"}
    f = preset["fixed_deflection"]
    out[fixed_folder(preset)] = {"model": f["model"], "dog_model": f["dog_model"], "overrides": list(f["overrides"]),
                                 "part": "fixed_deflection"}
    return out


def planned_runs(preset: dict) -> list[tuple[str, float, int]]:
    """Every run ``(folder, speed ratio, seed)``, each once, in launch order."""
    table, schemes, f = preset["table"], preset["schemes"], preset["fixed_deflection"]
    runs = [(name, eta, seed) for name in table["pairs"] for eta in table["speed_ratios"] for seed in table["seeds"]]
    runs += [(scheme_folder(preset, s), schemes["speed_ratio"], seed) for s in schemes["schemes"] for seed in schemes["seeds"]]
    runs += [(fixed_folder(preset), f["speed_ratio"], seed) for seed in f["seeds"]]
    seen, out = set(), []
    for run in runs:
        if run not in seen:
            seen.add(run)
            out.append(run)
    return out


def member_config(preset: dict, runs, folder: str, speed_ratio: float, seed: int) -> dict:
    """A run's resolved config, as ``train/selfplay.py`` composes it (plain containers), ``resume=true``:
    the folder's overrides, then ``schemes.overrides`` for a run the schemes compare (the table's
    runs of the schemes' pair, speed ratio and seeds among them), then ``training.common``."""
    from .compose import run_config

    where = folders(preset)[folder]
    s = preset["schemes"]
    compared = speed_ratio == s["speed_ratio"] and seed in s["seeds"] and \
        folder in {scheme_folder(preset, name) for name in s["schemes"]}
    path = run_dir(runs, folder, speed_ratio, seed).resolve()
    if not SAFE_PATH.fullmatch(str(path)):
        raise ValueError(f"invalid runs folder {str(path)!r}: Hydra overrides need a path of letters, digits and _ . - /")
    overrides = [f"model={where['model']}", f"dog_model={where['dog_model']}", *where["overrides"],
                 *(s["overrides"] if compared else []), *preset["training"]["common"]]
    return run_config("selfplay", overrides, {"env.speed_ratio": speed_ratio, "seed": seed, "run_dir": str(path),
                                              "resume": True})


def planned_populations(preset: dict):
    """One self-play population per run folder (its speed ratios and seeds stacked), ``kind: selfplay``."""
    by_folder: dict[str, list] = {}
    for run in planned_runs(preset):
        by_folder.setdefault(run[0], []).append(run)
    plans = []
    for folder, runs in by_folder.items():
        cfg = member_config(preset, "runs", folder, runs[0][1], runs[0][2])
        plans.append(SelfPlayPlan.of(folder, runs, [cfg]))
    return plans



# -- the cost model (what :mod:`.progress` and :func:`.sweep.packs` estimate a population by) -------
FRAMES_PER_EPISODE = {"ddpg": 9.0, "dqn": 6.7}  # self-play frames per episode per unit of η, by the dog's algorithm
# (results/selfplay/runs.csv at b81c4ec: 3,000-episode runs at η = 2 and 3). Measured on this machine at η = 3,
# continuous (a DDPG pair's run of 100 episodes): a grading's two DP solves (the dog's best response, the
# sheep's best dog) take 1.4 oracle solves' time (9.2 + 5.6 s against sweep.solve_seconds' 10.6 s), and its
# plays (the named sheep, the best responses, the worst case) 1.8 ms per start (18 s on 10,000).
SOLVES_PER_GRADING = 2.0  # 1.4 measured alone; 2.0 in the full run, beside other jobs
PLAY_SECONDS = 1.8e-3
# The first full run (300 continuous episodes) took 1.5 times the training this model gave a DDPG dog's
# populations (its many members' updates), about what it gave the DQN pair's: the DDPG dog's steps are scaled.
DDPG_DOG_STEPS = 1.5


@dataclass
class SelfPlayPlan(PopulationPlan):
    """A self-play population's plan (``kind: selfplay``; ``algorithm``: ``<dog's>-<sheep's>``),
    with what its gradings cost: the gradings per run, and the starts of each and of the final grade."""

    gradings: int = 0
    periodic_episodes: int = 0
    grade_episodes: int = 0
    final_solves: bool = True  # False where the last grading is at the end: the final grade's solves are its

    @classmethod
    def of(cls, name: str, runs: list, cfgs: list[dict]) -> "SelfPlayPlan":
        """The plan of ``runs`` from their configs (the first's learners and budget stand for all)."""
        cfg, budget = cfgs[0], cfgs[0]["budget"]
        episodes = max(c["budget"]["train_episodes"] for c in cfgs)
        return cls(name, f"{cfg['dog_model']['algorithm']}-{cfg['model']['algorithm']}", list(runs), episodes, kind=KIND,
                   action_set=cfg["env"]["sheep_action"],
                   gradings=episodes // budget["eval_every"] if budget["eval_every"] else 0,
                   periodic_episodes=budget["periodic_eval_episodes"], grade_episodes=budget["eval_episodes"],
                   final_solves=not budget["eval_every"] or episodes % budget["eval_every"] != 0)

    @property
    def cost(self) -> float:
        """Estimated seconds on one core: both sides' learner steps (:data:`.sweep.COST_MODEL`'s
        per-step parts for each side's algorithm) until the slowest member is done, then per run
        its gradings and its final grade, each two DP solves (the dog's best response, the
        sheep's best dog: :data:`SOLVES_PER_GRADING` oracle solves, :func:`.sweep.solve_seconds`;
        none in the final grade where the last grading was at the end) and its plays."""
        if not self.runs:
            return 0.0
        dog, sheep = self.algorithm.split("-")
        step, member = COST_MODEL[dog][1] + COST_MODEL[sheep][1], COST_MODEL[dog][2] + COST_MODEL[sheep][2]
        frames = FRAMES_PER_EPISODE.get(dog, 9.0) * self.episodes
        etas = [eta for _, eta, _ in self.runs]
        train = frames * (max(etas) * step + sum(etas) * member) * (DDPG_DOG_STEPS if dog == "ddpg" else 1.0)
        solves = self.gradings + self.final_solves
        grade = sum(solves * SOLVES_PER_GRADING * solve_seconds(self.action_set, eta) for eta in etas)
        plays = len(etas) * PLAY_SECONDS * (self.grade_episodes + self.gradings * self.periodic_episodes)
        return train + grade + plays
