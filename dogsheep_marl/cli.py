"""The ``dogsheep`` command line: evaluation tables, recordings and plots.

``dogsheep evaluate --sheep straight,random,kinematic,tangent --episodes 100000``
plays every listed sheep against the dog on the canonical protocol and prints
one table row each; ``--json`` writes the same numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from . import evaluation
from .atomic import write_json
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


def _make_dog(name: str, params: GameParams):
    if name not in DOG_POLICIES:
        raise ValueError(f"unknown dog {name!r}; known: {sorted(DOG_POLICIES)}")
    return make_policy(name, params)


def run_evaluate(args) -> dict:
    params = _game_params(args)
    rows = {}
    names = [s for s in args.sheep.split(",") if s]
    iterator = names
    if len(names) > 1 and not args.quiet:
        from tqdm import tqdm

        iterator = tqdm(names, desc="evaluating", unit="policy", file=sys.stderr)
    for name in iterator:
        sheep, sheep_params = _make_sheep(name, params)
        dog = _make_dog(args.dog, sheep_params)
        rows[name] = evaluation.evaluate(sheep, dog, sheep_params, args.episodes, args.seed, args.backend)
        rows[name]["params"] = sheep_params.as_dict()
    _add_fraction_of_oracle(rows, args)
    report = {
        "protocol_version": evaluation.PROTOCOL_VERSION,
        "dog": args.dog,
        "episodes": args.episodes,
        "seed": args.seed,
        "params": params.as_dict(),
        "results": rows,
    }
    return report


def _add_fraction_of_oracle(rows: dict, args) -> None:
    """Give every row ``oracle_escape_rate``, the oracle sheep's escape rate on the
    same starts under the row's own parameters (its action set), and
    ``fraction_of_oracle``. The oracle is solved against the scripted dog, so
    these stay ``None`` for any other dog, or with ``--no-oracle``."""
    def key(row):
        return tuple(sorted(row["params"].items()))

    oracle_rates = {key(row): row["escape_rate"] for name, row in rows.items() if name == "oracle"}
    for row in rows.values():
        row["oracle_escape_rate"] = row["fraction_of_oracle"] = None
        if args.no_oracle or args.dog != "scripted":
            continue
        if key(row) not in oracle_rates:
            params = GameParams(**row["params"])
            oracle, _ = _make_sheep("oracle", params)
            oracle_rates[key(row)] = evaluation.evaluate(
                oracle, _make_dog(args.dog, params), params, args.episodes, args.seed, args.backend
            )["escape_rate"]
        row["oracle_escape_rate"] = oracle_rates[key(row)]
        if row["oracle_escape_rate"] > 0:
            row["fraction_of_oracle"] = row["escape_rate"] / row["oracle_escape_rate"]


def format_table(report: dict) -> str:
    """The evaluation report as an aligned text table."""
    head = (f"{'sheep':<22} {'escape':>7} {'95% CI':>17} {'of oracle':>9} {'return':>8} {'length':>7}  "
            f"{'M0':>6} {'M1':>6} {'Mr-M1':>6}")
    lines = [
        f"dog: {report['dog']}, episodes: {report['episodes']}, seed: {report['seed']}, "
        f"protocol v{report['protocol_version']}, speed_ratio: {report['params']['speed_ratio']}",
        head,
        "-" * len(head),
    ]
    for name, r in report["results"].items():
        regions = [r["by_birth_region"][k]["escape_rate"] for k in ("M0", "M1", "MR_MINUS_M1")]
        cells = " ".join(f"{v:6.3f}" if v is not None else f"{'-':>6}" for v in regions)
        frac = r.get("fraction_of_oracle")
        frac = f"{frac:9.1%}" if frac is not None else f"{'-':>9}"
        lines.append(
            f"{name:<22} {r['escape_rate']:7.4f} [{r['ci_low']:.4f}, {r['ci_high']:.4f}] {frac} "
            f"{r['mean_return']:8.3f} {r['mean_length']:7.2f}  {cells}"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dogsheep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("evaluate", help="escape rates of sheep policies against a dog")
    ev.add_argument("--sheep", default="straight,random,kinematic,tangent,oracle",
                    help="comma-separated: named sheep, 'oracle', or 'checkpoint:PATH'")
    ev.add_argument("--no-oracle", action="store_true",
                    help="skip the 'of oracle' column (it solves the oracle for each action set)")
    ev.add_argument("--dog", default="scripted", help=f"one of {sorted(DOG_POLICIES)}")
    ev.add_argument("--episodes", type=int, default=10_000)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--backend", choices=evaluation.BACKENDS, default="numpy",
                    help="numpy (default, fastest here) or batched (the TorchRL env)")
    ev.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_game_options(ev, EVAL_DEFAULTS)
    rec = sub.add_parser("record", help="record one episode of a sheep against a dog as a GIF")
    rec.add_argument("--sheep", default="tangent", help="a named sheep, 'oracle', or 'checkpoint:PATH'")
    rec.add_argument("--dog", default="scripted", help=f"one of {sorted(DOG_POLICIES)}")
    rec.add_argument("--seed", type=int, default=0, help="the episode's start (reset seed)")
    rec.add_argument("--fps", type=int, default=20)
    rec.add_argument("--out", default="episode.gif", help="output path, ending in .gif")
    _add_game_options(rec, EVAL_DEFAULTS)
    fig2 = sub.add_parser("fig2", help="the paper's Fig. 2 (M0, M1, Mr\\M1) with the oracle's exact escape set, as PNG")
    fig2.add_argument("--out", default="fig2.png", help="output PNG path")
    _add_game_options(fig2, EVAL_DEFAULTS)
    emap = sub.add_parser("escape-map", help="a sheep's outcome over starting (rs, Δθ) beside the oracle's, as PNG")
    emap.add_argument("--sheep", default="straight", help="a named sheep, 'oracle', or 'checkpoint:PATH'")
    emap.add_argument("--out", default="escape_map.png", help="output PNG path")
    _add_game_options(emap, EVAL_DEFAULTS)
    return parser


def run_plot(args) -> str:
    from .analysis import plots

    if not args.out.lower().endswith(".png"):
        raise ValueError(f"invalid output path {args.out!r}: must end in .png")
    if args.command == "fig2":
        plots.plot_fig2(_game_params(args), args.out)
    else:
        sheep, params = _make_sheep(args.sheep, _game_params(args))
        plots.plot_escape_map(sheep, params, args.out)
    return f"wrote {args.out}"


def run_record(args) -> str:
    from .recording import play_frames, save_gif

    sheep, params = _make_sheep(args.sheep, _game_params(args))
    frames, info = play_frames(sheep, _make_dog(args.dog, params), params, seed=args.seed)
    save_gif(frames, args.out, fps=args.fps)
    outcome = Outcome(info["outcome"]).name.lower()
    return f"wrote {args.out}: {len(frames) - 1} steps, {outcome}"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "evaluate":
            report = run_evaluate(args)
            print(format_table(report))
            if args.json:
                write_json(args.json, report)
        elif args.command == "record":
            print(run_record(args))
        else:
            print(run_plot(args))
    except ValueError as err:
        parser.exit(2, f"dogsheep: error: {err}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
