"""The ``dogsheep`` command line: evaluation tables, recordings and plots,
training runs (``dogsheep train dqn|ddpg|population|selfplay [overrides]``) and the
reproduction (``dogsheep reproduce PRESET``), from any folder once installed.

``dogsheep evaluate --sheep straight,random,kinematic,tangent --episodes 100000``
grades every listed sheep against the dog (:func:`dogsheep_marl.grading.grade`:
paired with the oracle of its action set on the same starts) and prints one
table row each; ``--json`` writes the same numbers.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys

from . import evaluation
from .atomic import write_json
from .errors import USER_ERRORS, ConfigError
from .params import GameParams
from .rules import Outcome
from .policies import DOG_POLICIES, SHEEP_POLICIES, make_policy

# Named deflection sheep are played with exact deflections unless the user asks
# otherwise; the action set changes only how actions map to deflections.
EVAL_DEFAULTS = {"sheep_action": "continuous"}


def _add_game_options(parser: argparse.ArgumentParser, defaults: dict):
    group = parser.add_argument_group("game parameters (docs/rules.md)")
    for f in dataclasses.fields(GameParams):
        if not f.init:
            continue
        default = defaults.get(f.name, f.default)
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            group.add_argument(flag, type=_parse_bool, default=default, metavar="{true,false}")
        else:
            kind = {"float": float, "int": int, "str": str}.get(f.type if isinstance(f.type, str) else f.type.__name__, str)
            group.add_argument(flag, type=kind, default=default)


def _parse_bool(text: str) -> bool:
    low = text.lower()
    if low in ("true", "1", "yes", "on"):
        return True
    if low in ("false", "0", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _game_params(args) -> GameParams:
    names = [f.name for f in dataclasses.fields(GameParams) if f.init]
    return GameParams(**{n: getattr(args, n) for n in names})


def _make_sheep(name: str, params: GameParams):
    """A sheep policy by name, and the parameters it is evaluated under."""
    if name.startswith("checkpoint:"):
        from .training.checkpoint import load_policy

        policy = load_policy(name.split(":", 1)[1])
        return policy, policy.params
    if name == "oracle":
        from .analysis.oracle import solve

        return solve(params).policy(), params
    if name not in SHEEP_POLICIES:
        raise ValueError(f"unknown sheep {name!r}; known: {sorted(SHEEP_POLICIES) + ['oracle', 'checkpoint:PATH']}")
    return make_policy(name, params), params


def _make_dog(name: str, params: GameParams, resolution=None):
    """A dog policy by name: one of :data:`DOG_POLICIES`, or ``"best"``, the
    min-max dog of ``params`` (its sheep's action set; docs/game_value.md),
    solved by the oracle module (cached like the oracle) at ``resolution``
    (``None``: the default), or ``"checkpoint:PATH"``, a learned dog
    (:func:`_checkpoint_dog`)."""
    if name == "best":
        from .analysis.oracle import solve_best_dog

        return solve_best_dog(params, resolution=resolution).dog_policy()
    if name.startswith("checkpoint:"):
        return _checkpoint_dog(name.split(":", 1)[1], params)
    if name not in DOG_POLICIES:
        raise ValueError(f"unknown dog {name!r}; known: {sorted(DOG_POLICIES) + ['best', 'checkpoint:PATH']}")
    return make_policy(name, params)


DOG_GAME_FIELDS = ("radius", "dog_speed", "speed_ratio", "dog_size", "sheep_size", "dog_action")


def _checkpoint_dog(path: str, params: GameParams):
    """A learned dog from a checkpoint (a self-play run's ``dog.pt``), played in
    ``params``: its game must agree with the dog's in everything the dog's
    observations and actions depend on (the sheep's action set may differ)."""
    from .training.checkpoint import load_policy

    dog = load_policy(path)
    if dog.agent != "dog":
        raise ValueError(f"invalid --dog checkpoint:{path}: it holds a {dog.agent}, not a dog")
    differ = [f"{k}={getattr(params, k)!r} (the dog's: {getattr(dog.params, k)!r})"
              for k in DOG_GAME_FIELDS if getattr(params, k) != getattr(dog.params, k)]
    if differ:
        raise ValueError(f"invalid --dog checkpoint:{path}: it was trained in another game: " + ", ".join(differ)
                         + "; pass the dog's values, e.g. --" + differ[0].split("=")[0].replace("_", "-"))
    return dog


@contextlib.contextmanager
def _input(what: str):
    """Turn a ``ValueError`` raised while reading the command line's input (game
    parameters, policy names, paths, checkpoints) into a :class:`ConfigError`,
    printed as one line; a ``ValueError`` raised later, while the work runs, is a
    bug and keeps its traceback."""
    try:
        yield
    except USER_ERRORS:
        raise
    except ValueError as err:
        raise ConfigError(str(err)) from err


def _sheep_names(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError(f"invalid --sheep {text!r}: name at least one sheep (comma-separated: named sheep, "
                         f"'oracle' or 'checkpoint:PATH'; named: {sorted(SHEEP_POLICIES)})")
    return names


DEFAULT_SHEEP = "straight,random,kinematic,tangent,oracle"


def _leave_out_a_large_oracle(args, params: GameParams, names: list[str]) -> None:
    """With the default sheep list, leave the oracle (its row and every row's
    oracle columns) out when its estimated cost is over the limit, and say so."""
    from .analysis import oracle

    try:
        oracle.check_cost(params)
    except USER_ERRORS as err:
        names.remove("oracle")
        args.no_oracle = True
        print(f"dogsheep: the oracle is left out of this table: {err}", file=sys.stderr)


def run_evaluate(args) -> dict:
    """Grade every listed sheep (:func:`dogsheep_marl.grading.grade`) in its own
    game: the command line's, or for a checkpoint the game it was trained in."""
    from . import grading

    with _input("evaluate"):
        params = _game_params(args)
        names = _sheep_names(args.sheep or DEFAULT_SHEEP)
        if args.sheep is None and not args.no_oracle:
            _leave_out_a_large_oracle(args, params, names)
        if args.episodes < 1:
            raise ValueError(f"invalid --episodes (n_episodes) {args.episodes}: must be an integer >= 1")
        players = {}
        for name in names:
            sheep, sheep_params = _make_sheep(name, params)
            players[name] = (sheep, sheep_params, _make_dog(args.dog, sheep_params))
    rows = {}
    iterator = names
    if len(names) > 1 and not args.quiet:
        from tqdm import tqdm

        iterator = tqdm(names, desc="grading", unit="policy", file=sys.stderr)
    for name in iterator:
        sheep, sheep_params, dog = players[name]
        rows[name] = grading.grade(sheep, sheep_params, dog, args.episodes, args.seed, backend=args.backend,
                                   oracle=not args.no_oracle, resolution_error=args.resolution_error, baselines=False)
        rows[name]["params"] = sheep_params.as_dict()
    return {
        "protocol_version": evaluation.PROTOCOL_VERSION,
        "grade_version": grading.GRADE_VERSION,
        "dog": args.dog,
        "episodes": args.episodes,
        "seed": args.seed,
        "params": params.as_dict(),
        "results": rows,
    }


def format_table(report: dict) -> str:
    """The graded rows as an aligned text table. Every row names its own game
    (speed ratio and action set, and any parameter that differs from the
    command line's, as a checkpoint's own game may)."""
    head = (f"{'sheep':<22} {'escape':>7} {'95% CI':>17} {'oracle':>7} {'regret':>7} {'of oracle':>9} "
            f"{'return':>8} {'timeout':>7}  {'M0':>6} {'M1':>6} {'Mr-M1':>6}  game")
    lines = [
        f"dog: {report['dog']}, episodes: {report['episodes']}, seed: {report['seed']}, "
        f"protocol v{report['protocol_version']}, grade v{report['grade_version']}; "
        "oracle: its escape rate on the same starts, in the row's own action set; regret in points",
        head,
        "-" * len(head),
    ]
    base = report["params"]
    for name, r in report["results"].items():
        regions = [r["by_birth_region"][k]["escape_rate"] for k in ("M0", "M1", "MR_MINUS_M1")]
        cells = " ".join(f"{v:6.3f}" if v is not None else f"{'-':>6}" for v in regions)
        if r["oracle_escape_rate"] is None:
            oracle = f"{'-':>7} {'-':>7} {'-':>9}"
        else:
            flag = "!" if r["oracle_flag"] else " "
            oracle = f"{r['oracle_escape_rate']:7.4f} {r['regret_points']:7.2f} {r['fraction_of_oracle']:8.1%}{flag}"
        own = r["params"]
        game = ", ".join(f"{k}={v}" for k, v in own.items() if k in ("speed_ratio", "sheep_action") or base.get(k) != v)
        lines.append(
            f"{name:<22} {r['escape_rate']:7.4f} [{r['escape_ci_low']:.4f}, {r['escape_ci_high']:.4f}] {oracle} "
            f"{r['mean_return']:8.3f} {r['truncation_rate']:7.1%}  {cells}  {game}"
        )
    if any(r.get("oracle_flag") for r in report["results"].values()):
        lines.append("!: the sheep escapes from starts the oracle does not (a flag on the DP's resolution)")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dogsheep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("evaluate", help="escape rates of sheep policies against a dog")
    ev.add_argument("--sheep", default=None,
                    help=f"comma-separated: named sheep, 'oracle', or 'checkpoint:PATH' (default {DEFAULT_SHEEP}; "
                         "the oracle is left out of the default when its estimated cost is over the limit)")
    ev.add_argument("--no-oracle", action="store_true",
                    help="skip the oracle's columns (it solves the oracle for each action set)")
    ev.add_argument("--resolution-error", action="store_true",
                    help="also solve the oracle at the fine resolution, for the DP's error (slower)")
    ev.add_argument("--dog", default="scripted", help=f"one of {sorted(DOG_POLICIES) + ['best']} "
                    "('best': the min-max dog for the sheep's action set, docs/game_value.md), or 'checkpoint:PATH' "
                    "(a learned dog, e.g. a self-play run's dog.pt)")
    ev.add_argument("--episodes", type=int, default=10_000)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--backend", choices=evaluation.BACKENDS, default="numpy",
                    help="numpy (default, fastest here) or batched (the TorchRL env)")
    ev.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_game_options(ev, EVAL_DEFAULTS)
    rec = sub.add_parser("record", help="record one episode of a sheep against a dog as a GIF")
    rec.add_argument("--sheep", default="tangent", help="a named sheep, 'oracle', or 'checkpoint:PATH'")
    rec.add_argument("--dog", default="scripted", help=f"one of {sorted(DOG_POLICIES) + ['best']} "
                     "('best': the min-max dog for the sheep's action set, docs/game_value.md), or 'checkpoint:PATH' "
                    "(a learned dog, e.g. a self-play run's dog.pt)")
    rec.add_argument("--seed", type=int, default=0, help="the episode's start (reset seed)")
    rec.add_argument("--fps", type=int, default=20)
    rec.add_argument("--out", default="episode.gif", help="output path, ending in .gif")
    _add_game_options(rec, EVAL_DEFAULTS)
    ply = sub.add_parser("play", help="play the sheep (or the dog) yourself, with the keyboard or mouse, in a window, "
                         "against a dog or a sheep, with the oracle's escape set (docs/play.md)")
    ply.add_argument("--you", choices=("sheep", "dog"), default="sheep", help="the side you play (default sheep)")
    ply.add_argument("--dog", default=None, help=f"your opponent when you play the sheep: one of "
                     f"{sorted(DOG_POLICIES) + ['best']} ('best': the min-max dog) or 'checkpoint:PATH' (default scripted)")
    ply.add_argument("--sheep", default=None, help="your opponent when you play the dog: a named sheep "
                     f"{sorted(SHEEP_POLICIES)}, 'oracle' or 'checkpoint:PATH' (default tangent)")
    ply.add_argument("--seed", type=int, default=0, help="the first game's start (reset seed); each new game the next")
    ply.add_argument("--steps-per-second", type=float, default=12.0, help="the game's pace (default 12)")
    ply.add_argument("--record", metavar="PATH.gif", default=None,
                     help="write each finished game, with the oracle's replay, to this GIF (later games: PATH-2.gif, ...)")
    ply.add_argument("--resolution", choices=("coarse", "default", "fine"), default="default",
                     help="the oracle's DP resolution (docs/oracle.md; coarse solves in about a quarter of the time)")
    _add_game_options(ply, EVAL_DEFAULTS)
    fig2 = sub.add_parser("fig2", help="the paper's Fig. 2 (M0, M1, Mr\\M1) with the oracle's escapable set (the DP's), as PNG")
    fig2.add_argument("--out", default="fig2.png", help="output PNG path")
    _add_game_options(fig2, EVAL_DEFAULTS)
    emap = sub.add_parser("escape-map", help="a sheep's outcome over starting (rs, Δθ) beside the oracle's, as PNG")
    emap.add_argument("--sheep", default="straight", help="a named sheep, 'oracle', or 'checkpoint:PATH'")
    emap.add_argument("--out", default="escape_map.png", help="output PNG path")
    _add_game_options(emap, EVAL_DEFAULTS)
    cross = sub.add_parser("crossplay", help="every finished self-play run's final dog against every run's final sheep "
                           "on the same starts: a matrix of escape rates (CSV, JSON and a PNG heatmap; docs/training.md)")
    cross.add_argument("runs", nargs="+", metavar="RUN_DIR", help="finished self-play run folders (of one game)")
    cross.add_argument("--episodes", type=int, default=10_000)
    cross.add_argument("--seed", type=int, default=0)
    cross.add_argument("--out", default="crossplay", help="output folder (default crossplay)")
    # These two hand their arguments on unparsed (main() dispatches them first): to train/reproduce.py's
    # own parser and to Hydra's, so `dogsheep reproduce --help` and `dogsheep train dqn --help` are theirs.
    rep = sub.add_parser("reproduce", add_help=False,
                         help="train, evaluate and report a preset: PRESET [key=value ...] [--runs DIR] [--out DIR] "
                              "[--no-train] (train/reproduce.py; docs/reproduce.md)")
    rep.add_argument("args", nargs=argparse.REMAINDER)
    trn = sub.add_parser("train", add_help=False,
                         help="train one run: dqn|ddpg|population|selfplay [Hydra overrides ...] (train/<script>.py, "
                              "configs/<script>.yaml; docs/training.md)")
    trn.add_argument("args", nargs=argparse.REMAINDER)
    return parser


def run_plot(args) -> str:
    from .analysis import plots

    with _input("plot"):
        if not args.out.lower().endswith(".png"):
            raise ValueError(f"invalid output path {args.out!r}: must end in .png")
        params = _game_params(args)
        sheep = None if args.command == "fig2" else _make_sheep(args.sheep, params)
    if sheep is None:
        plots.plot_fig2(params, args.out)
    else:
        plots.plot_escape_map(*sheep, args.out)
    return f"wrote {args.out}"


def run_record(args) -> str:
    from .recording import play_frames, save_gif

    with _input("record"):
        if not args.out.lower().endswith(".gif"):
            raise ValueError(f"invalid output path {args.out!r}: must end in .gif")
        sheep, params = _make_sheep(args.sheep, _game_params(args))
        dog = _make_dog(args.dog, params)
    frames, info = play_frames(sheep, dog, params, seed=args.seed)
    save_gif(frames, args.out, fps=args.fps)
    outcome = Outcome(info["outcome"]).name.lower()
    return f"wrote {args.out}: {len(frames) - 1} steps, {outcome}"


PLAY_OPPONENTS = {"sheep": ("dog", "scripted"), "dog": ("sheep", "tangent")}  # your side: (the other, its default)
PLAY_NAMES = {"scripted": "the scripted dog (eq. 11)", "best": "the min-max dog", "oracle": "the oracle sheep"}


def _play_setup(args):
    """``dogsheep play``'s input, checked before anything is solved or opened:
    ``(params, opponent, the opponent's name on screen)``."""
    other, default = PLAY_OPPONENTS[args.you]
    if getattr(args, args.you) is not None:
        raise ValueError(f"invalid --{args.you} {getattr(args, args.you)!r}: you play the {args.you} (--you {args.you}); "
                         f"name your opponent with --{other}, or play the other side with --you {other}")
    if not (args.steps_per_second > 0 and math.isfinite(args.steps_per_second)):
        raise ValueError(f"invalid --steps-per-second {args.steps_per_second}: must be a finite number > 0")
    if args.record is not None and not args.record.lower().endswith(".gif"):
        raise ValueError(f"invalid --record {args.record!r}: must be a path ending in .gif")
    name = getattr(args, other) or default
    params = _game_params(args)
    if other == "dog":
        opponent = _make_dog(name, params, resolution=args.resolution)
    else:
        opponent, params = _make_sheep(name, params)
        if getattr(opponent, "agent", "sheep") != "sheep":
            raise ValueError(f"invalid --sheep {name}: it holds a {opponent.agent}, not a sheep")
    shown = PLAY_NAMES.get(name, f"the {other} of {name}" if ":" in name else f"the {name} {other}")
    return params, opponent, shown


def run_play(args) -> None:
    """``dogsheep play``: a person against a policy in a window (:mod:`dogsheep_marl.play`,
    :mod:`dogsheep_marl.play_window`)."""
    from gymnasium.error import DependencyNotInstalled

    from .play import solve_oracle

    with _input("play"):
        params, opponent, shown = _play_setup(args)
        try:
            from .play_window import PlayWindow, check_display

            check_display()
        except DependencyNotInstalled as err:  # no pygame: how to install it
            raise ValueError(str(err)) from None
        cached = "once; then it is cached" if args.you == "sheep" else "the best dog against this sheep"
        print(f"dogsheep play: solving the oracle of this game ({cached})...", file=sys.stderr)
        oracle = solve_oracle(args.you, opponent, params, args.resolution)
        window = PlayWindow(args.you, opponent, shown, oracle, params, seed=args.seed,
                            steps_per_second=args.steps_per_second, record=args.record)
    window.run()


def _load_script(name: str):
    """The package's ``train/<name>.py`` as a module (:func:`dogsheep_marl.resources.train_script`)."""
    import importlib.util

    from .resources import train_script

    spec = importlib.util.spec_from_file_location(f"dogsheep_marl_train_{name}", train_script(name))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_reproduce(argv: list[str]) -> int:
    """``dogsheep reproduce ...``: train/reproduce.py's main, recorded under this command's name."""
    return _load_script("reproduce").main(argv, command="dogsheep reproduce")


TRAIN_SCRIPTS = ("dqn", "ddpg", "population", "selfplay", "imitation")


def run_train(argv: list[str]) -> int:
    """``dogsheep train SCRIPT [overrides]``: runs ``train/SCRIPT.py`` as its own command line would
    (Hydra reads ``sys.argv``; ``--multirun``, ``--cfg job`` and ``--help`` are Hydra's)."""
    import runpy

    from .resources import train_script

    if not argv or argv[0] not in TRAIN_SCRIPTS:
        got = repr(argv[0]) if argv else "nothing"
        raise SystemExit(f"dogsheep train: error: the first argument must be one of {list(TRAIN_SCRIPTS)}, got {got}")
    script = str(train_script(argv[0]))
    saved = sys.argv
    sys.argv = [script, *argv[1:]]
    try:
        runpy.run_path(script, run_name="__main__")
    finally:
        sys.argv = saved
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    words = sys.argv[1:] if argv is None else list(argv)
    if words and words[0] in ("reproduce", "train"):  # their own parsers read the rest
        return (run_reproduce if words[0] == "reproduce" else run_train)(words[1:])
    args = parser.parse_args(argv)
    try:
        if args.command == "evaluate":
            report = run_evaluate(args)
            print(format_table(report))
            if args.json:
                write_json(args.json, report)
        elif args.command == "record":
            print(run_record(args))
        elif args.command == "play":
            run_play(args)
        elif args.command == "crossplay":
            from .training.selfplay_crossplay import run_cross_play

            print(run_cross_play(args.runs, args.episodes, args.seed, args.out))
        else:
            print(run_plot(args))
    except USER_ERRORS as err:  # bad input; any other error is a bug and keeps its traceback
        parser.exit(2, f"dogsheep: error: {err}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
