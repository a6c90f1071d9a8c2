"""Can the DDPG actor's shape hold the η = 4.5 knife-edge escapes when it is fitted to the oracle hard?

``benchmarks/knife_edge.py`` found that behaviour cloning and DAgger at the imitation
rows' budgets (a few thousand oracle games, 30 epochs) take none of the knife-edge
escapes: their action along the oracle's dash is off by 0.01–0.04, and the escape
needs about 0.003 (docs/training.md, *η = 4.5*). This asks whether a much harder fit
closes that gap, with the tools a supervised fit has:

* **more data**: ``--games`` oracle games against the scripted dog (every state visited,
  labelled with the oracle's action; :func:`dogsheep_marl.training.imitation.collect`);
* **a long, annealed fit**: ``--epochs`` passes of minibatch Adam (batches of 1,024), the
  learning rate on a one-cycle schedule (peak 2e-3, down to 2e-6);
* **margin weighting**: each state's squared error weighted by ``1 + --knife-weight``
  where the oracle's margin there is in ``(0, 0.5]`` distance units (the knife-edge
  states, where precision decides the escape), 1 elsewhere;
* **DAgger** (``--dagger`` iterations): the network plays ``--games``/2 games, every state
  it visits is labelled by the oracle and added, and the fit runs again.

``--teacher hold`` labels the states with a composite teacher instead of the oracle: the
closed-form deadbeat hold inside ``r0 = R/η`` (imitation's ``teacher=hold``,
:mod:`dogsheep_marl.training.imitation_teacher`; ``benchmarks/knife_edge_hold.py`` found that with
the oracle outside it takes every knife-edge escape the oracle takes) and the oracle outside, its
action on radii ``≥ 100`` moved ``--shift`` towards the radial (into the middle of what the
escapes tolerate there); ``--far-weight`` adds to the weight of the knife-edge states beyond
radius 100. After the last fit it also plays the network on one band of radii with the
teacher elsewhere, to find where it loses the escapes (``--bands R0 R1 …``: the bands
``[R0, R1)``, ``[R1, R2)``, … instead of the default ones).

Three more tools, for the dash's end:

* ``--dart SIGMA …`` (DART, Laskey et al. 2017): for each ``SIGMA`` the teacher plays
  ``--games``/2 more games with Gaussian noise of that ``SIGMA`` on its action, and every
  state they visit is labelled with its clean action, so that the fit sees how the teacher
  corrects a small error, not only its own path; added before the first fit;
* ``--shift-from R``: where the teacher's shift starts (default 100; ``0`` shifts the whole
  dash from ``r0``);
* ``--offsets C …``: after the last fit, the network on radii ``≥ 100`` with its own action
  moved ``C`` (``+``: more tangential) and the teacher elsewhere: is the network's dash off
  by a steady amount that a constant would correct?

``--features relative`` feeds the network only the relative state ``(rs, Δθ)`` (the teacher's
action depends on nothing else); ``--fourier K SIGMA`` feeds it Fourier features of that state
(:class:`dogsheep_marl.training.models.FourierFeatures`) instead of the raw observation; ``--load
PATH …`` grades a network saved by ``--save`` (a project checkpoint) instead of fitting one, and with several paths the mean of their actions (an
ensemble); ``--seed`` seeds the initial weights and the games (default 0); ``--grade N`` grades
the final network with the project's grade (:func:`dogsheep_marl.grading.grade`) on the first
``N`` grade starts, paired with the oracle.

It prints, after each fit, the network's grade on the first 3,000 grade starts (seed 0):
its escapes as a share of the oracle's on the same starts, and the share it escapes of
the knife-edge starts (margin in ``(0, 0.5]``) and of the robust ones (margin > 2), as
``benchmarks/knife_edge.py`` does; and, along the oracle's own plays from 60 knife-edge
starts, the network's mean absolute error against the oracle's action by the sheep's radius.

Run: ``python benchmarks/knife_edge_fit.py [--games 20000] [--epochs 30] [--knife-weight 20] [--dagger 3]
[--teacher hold] [--shift 0.005] [--far-weight 100] [--dart 0.001 0.003] [--features relative]
[--fourier 256 8] [--seed 0]``
(about 8 minutes on one core with these; ``--save PATH`` keeps the network's weights).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from knife_edge import knife_edge_starts

from dogsheep_marl import dogsheep_v0, evaluation, grading
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import Outcome
from dogsheep_marl.training import imitation, load_policy, models
from dogsheep_marl.training.checkpoint import save_checkpoint
from dogsheep_marl.training.imitation_teacher import FAR, KNIFE, banded, hold_teacher

RADII = ((0, 30), (30, 40), (40, 44.4), (44.4, 46), (46, 60), (60, 100), (100, 200))  # the error's bins


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--eta", type=float, default=4.5)
    parser.add_argument("--games", type=int, default=20_000)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--knife-weight", type=float, default=20.0)
    parser.add_argument("--dagger", type=int, default=3)
    parser.add_argument("--save", default=None)
    parser.add_argument("--teacher", choices=("oracle", "hold"), default="oracle")
    parser.add_argument("--shift", type=float, default=0.0)
    parser.add_argument("--far-weight", type=float, default=0.0)
    parser.add_argument("--shift-from", type=float, default=FAR)
    parser.add_argument("--dart", type=float, nargs="*", default=[])
    parser.add_argument("--features", choices=tuple(models.OBSERVATION_FEATURES), default="full")
    parser.add_argument("--bands", type=float, nargs="+", default=None)
    parser.add_argument("--offsets", type=float, nargs="*", default=[])
    parser.add_argument("--load", nargs="+", default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fourier", type=float, nargs=2, default=None, metavar=("K", "SIGMA"))
    parser.add_argument("--grade", type=int, default=0, metavar="N")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    params, solution, starts, knife, robust, _ = knife_edge_starts(args.eta, 3000)
    oracle = solution.policy()
    dog = ScriptedDog(params)
    oracle_escapes = (evaluation.play(oracle, dog, params, starts)["outcome"] == Outcome.ESCAPED).sum()
    if args.teacher == "hold":  # from here on "oracle" is the teacher: the labels and the band's complement
        oracle = hold_teacher(params, oracle, args.shift, args.shift_from)
    fourier = None if args.fourier is None else [int(args.fourier[0]), args.fourier[1]]
    arch = imitation.network_architecture(params, hidden=args.hidden, features="relative" if fourier else args.features,
                                          fourier=fourier)  # Fourier features of the relative state

    torch.manual_seed(args.seed)
    net = models.policy_network(arch)
    generator = torch.Generator().manual_seed(args.seed)
    t0 = time.perf_counter()

    members = [net]  # --load with several files: the mean of their actions (an ensemble)

    def policy(obs):
        with torch.no_grad():
            seen = torch.as_tensor(obs, dtype=torch.float32)
            return torch.stack([m(seen) for m in members]).mean(0).numpy()

    def weights(obs: torch.Tensor) -> torch.Tensor:
        o = obs.double().numpy()
        m = solution.value(o[:, 0] * params.radius, np.arctan2(o[:, 1], o[:, 2]))
        knife_state, far = (m > 0) & (m <= KNIFE), o[:, 0] * params.radius >= FAR
        return torch.as_tensor(1.0 + args.knife_weight * knife_state + args.far_weight * (knife_state & far),
                               dtype=torch.float32)

    def fit(obs: torch.Tensor, labels: torch.Tensor) -> None:
        w, y, n, batch = weights(obs), labels.reshape(-1).float(), obs.shape[0], 1024
        optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
        schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=2e-3, total_steps=args.epochs * math.ceil(n / batch),
                                                       pct_start=0.1, final_div_factor=1e3)
        for _ in range(args.epochs):
            order = torch.randperm(n, generator=generator)
            for start in range(0, n, batch):
                idx = order[start:start + batch]
                loss = (w[idx] * (net(obs[idx]).reshape(-1) - y[idx]).square()).sum() / w[idx].sum()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                schedule.step()

    def report(name: str, states: int) -> None:
        escaped = evaluation.play(policy, dog, params, starts)["outcome"] == Outcome.ESCAPED
        print(f"| {name} | {states:,} | {escaped.sum() / oracle_escapes:.1%} | {escaped[knife].mean():.3f} "
              f"| {escaped[robust].mean():.3f} | {time.perf_counter() - t0:.0f} s |", flush=True)

    print(f"η = {args.eta:g}, 3,000 grade starts (seed 0): {knife.mean():.1%} knife-edge, {robust.mean():.1%} robust; "
          f"actor {args.hidden}, {args.games:,} games, {args.epochs} epochs, knife weight {args.knife_weight:g}")
    print("| fit | states | of the oracle | knife starts escaped | robust starts escaped | elapsed |")
    print("|---|---|---|---|---|---|")
    if args.load:
        members[:] = [load_policy(path).network for path in args.load]
        args.dagger = 0
    else:
        obs, labels, _ = imitation.collect(params, oracle, None, args.games, generator)
        for sigma in args.dart:
            more, more_labels, _ = imitation.collect(params, oracle, noisy(oracle, sigma, generator), args.games // 2,
                                                     generator, beta=0.0)
            obs, labels = torch.cat([obs, more]), torch.cat([labels, more_labels])
        fit(obs, labels)
    loaded = "the loaded network" if len(members) == 1 else f"the mean of {len(members)} loaded networks"
    report(loaded if args.load else "behaviour cloning", 0 if args.load else obs.shape[0])
    for i in range(args.dagger):
        more, more_labels, _ = imitation.collect(params, oracle, lambda s: torch.as_tensor(policy(s)), args.games // 2,
                                                 generator, beta=0.0)
        obs, labels = torch.cat([obs, more]), torch.cat([labels, more_labels])
        fit(obs, labels)
        report(f"DAgger {i + 1}", obs.shape[0])
    errors = dash_errors(params, oracle, policy, starts, np.nonzero(knife)[0][:60], dog)
    print("\nAlong the oracle's plays from 60 knife-edge starts, |network − oracle| by the sheep's radius:")
    print("| radius | states | mean | largest |\n|---|---|---|---|")
    for (lo, hi), (n, mean, top) in errors.items():
        print(f"| [{lo:g}, {hi:g}) | {n} | {mean:.4f} | {top:.3f} |")
    print("\nThe network on one band of radii, the teacher elsewhere:")
    print("| network on | of the oracle | knife starts escaped | robust starts escaped |\n|---|---|---|---|")
    bands = tuple(zip(args.bands[:-1], args.bands[1:])) if args.bands else \
        ((0, params.r0), (params.r0, math.inf), (params.r0, 50), (50, FAR), (FAR, math.inf))
    rows = [(f"[{lo:.4g}, {hi:.4g})", banded(oracle, policy, lo, hi, params.radius)) for lo, hi in bands]
    rows += [(f"[{FAR:g}, inf), moved {c:+g}", banded(oracle, policy, FAR, math.inf, params.radius, c))
             for c in args.offsets]
    for name, sheep in rows:
        escaped = evaluation.play(sheep, dog, params, starts)["outcome"] == Outcome.ESCAPED
        print(f"| {name} | {escaped.sum() / oracle_escapes:.1%} | {escaped[knife].mean():.3f} "
              f"| {escaped[robust].mean():.3f} |", flush=True)
    if args.save:
        save_checkpoint(args.save, {"group": "sheep", "model": "knife_edge_fit", "params": params.as_dict(),
                                    "config": vars(args), "policy": {"architecture": arch, "state_dict": net.state_dict()}})
    if args.grade:
        g = grading.grade(policy, params, None, args.grade, 0, resolution_error=False, baselines=False)
        print(f"\nThe project's grade on {args.grade:,} grade starts (seed 0): escapes {g['escape_rate']:.4f}, the oracle "
              f"{g['oracle_escape_rate']:.4f} on the same starts; regret {g['regret_points']:.2f} points "
              f"[{g['regret_points_low']:.2f}, {g['regret_points_high']:.2f}]; {g['fraction_of_oracle']:.1%} of the oracle")


def noisy(teacher, sigma: float, generator: torch.Generator):
    """The teacher with N(0, ``sigma``) on its action (clipped to ``[−1, 1]``): DART's behaviour policy."""
    def act(seen):
        a = torch.as_tensor(teacher(seen))
        return (a + sigma * torch.randn(a.shape, generator=generator)).clamp(-1.0, 1.0)
    return act


def dash_errors(params: GameParams, oracle, policy, starts, chosen, dog) -> dict:
    """The network's error against the oracle's action along the oracle's own plays from the starts ``chosen``."""
    radius, error = [], []
    for i in chosen:
        env = dogsheep_v0.parallel_env(**params.as_dict())
        obs, _ = env.reset(options={"sheep_r": starts[0][i], "sheep_theta": starts[1][i], "dog_theta": starts[2][i]})
        while env.agents:
            o = obs["sheep_0"]
            a = np.asarray(oracle(o[None]), dtype=np.float32)[0]
            radius.append(o[0] * params.radius)
            error.append(abs(float(policy(o[None])[0, 0]) - float(a[0])))
            obs, *_ = env.step({"sheep_0": a, "dog_0": dog(obs["dog_0"])})
    radius, error = np.array(radius), np.array(error)
    out = {}
    for lo, hi in RADII:
        m = (radius >= lo) & (radius < hi)
        if m.any():
            out[(lo, hi)] = (int(m.sum()), float(error[m].mean()), float(error[m].max()))
    return out


if __name__ == "__main__":
    main()
