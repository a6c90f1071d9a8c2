"""Milliseconds per gradient update of M stacked members: the learning core against PyTorch's ensembling, one run.

Both sides do the same update of the paper's networks on the same replay (batch
64; DQN: the 64 × 64 Q-network, smooth-L1 TD(0) loss; DDPG: the 128 × 128 actor
and critic), clip each member's gradient, step Adam and move the soft targets:

* ``core``: :meth:`dogsheep_marl.training.learner.StackedLearner.update` (stacked
  ``baddbmm`` weights, autograd on the sum of the members' losses, fused
  ``torch.optim.Adam``);
* ``vmap``: the recipe of PyTorch's model-ensembling tutorial, ``torch.func.stack_module_state``
  of M plain networks, ``vmap(grad(loss))`` over ``functional_call``, the same Adam,
  clip and targets (DQN only: the recipe's one network).

Run: ``python benchmarks/update_speed.py [--members 1 45 1000] [--json out.json]``
(one thread and freed memory kept, as training runs; ``--allocator glibc`` leaves the C
library's thresholds as they are, :mod:`dogsheep_marl.training.allocator`). The figures in
``docs/population.md`` are its output.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from pathlib import Path

import torch
from torch import nn

from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training import models
from dogsheep_marl.training.allocator import keep_freed_memory
from dogsheep_marl.training.config import learner_config
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.optim import clip_per_member

N_ACTIONS = 9  # the attenuated action set


def model_cfg(name: str):
    """``configs/model/NAME.yaml`` as Hydra composes it (its schema's defaults and what it states)."""
    from types import SimpleNamespace

    return SimpleNamespace(**learner_config(name))


def filled(name: str, members: int) -> StackedLearner:
    """A learner of ``members`` with 500 random transitions each in memory."""
    cfg = model_cfg(name)
    learner = StackedLearner(cfg, N_ACTIONS if cfg.algorithm == "dqn" else 1, list(range(members)))
    g = torch.Generator().manual_seed(0)
    for _ in range(500):
        action = (torch.randint(N_ACTIONS, (members,), generator=g) if cfg.algorithm == "dqn"
                  else torch.rand(members, 1, generator=g) * 2 - 1)
        obs = torch.rand(members, N_OBS, generator=g)
        learner.store(obs, obs, action, torch.randn(members, generator=g), torch.zeros(members))
    return learner


def timed(step, repeats: int) -> tuple[float, float]:
    """The best of three means of ``repeats`` calls (after three calls of warm-up), in ms, and
    the page faults (minor: pages the kernel gave the process afresh) per call over all three."""
    for _ in range(3):
        step()
    best, faults = float("inf"), resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeats):
            step()
        best = min(best, (time.perf_counter() - start) / repeats * 1e3)
    return best, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / (3 * repeats)


def core(name: str, members: int, repeats: int) -> tuple[float, float]:
    learner, g = filled(name, members), torch.Generator().manual_seed(1)
    with torch.no_grad():
        return timed(lambda: learner.update(g), repeats)


def vmap_dqn(members: int, repeats: int) -> float:
    """PyTorch's ensembling recipe for the same DQN update."""
    from torch.func import functional_call, grad, stack_module_state, vmap

    learner, g = filled("dqn", members), torch.Generator().manual_seed(1)
    cfg = learner.mcfg
    nets = [learner.export(m) for m in range(members)]
    params, buffers = stack_module_state(nets)
    targets = {k: v.clone() for k, v in params.items()}
    base = models.policy_network(learner.architecture).to("meta")
    optimiser = torch.optim.Adam(list(params.values()), lr=cfg.lr, fused=True)

    def loss(p, b, obs, action, reward, next_obs, terminated, target):
        next_q = functional_call(base, (target, b), (next_obs,)).max(-1).values
        y = (reward + cfg.gamma * (1 - terminated) * next_q).detach()
        q = functional_call(base, (p, b), (obs,)).gather(-1, action).squeeze(-1)
        return nn.functional.smooth_l1_loss(q, y)

    per_member = vmap(grad(loss))

    def step():
        batch = learner.replay.sample(cfg.batch_size, g)
        grads = per_member(params, buffers, batch["observation"], batch["action"].long(),
                           batch["reward"].squeeze(-1), batch["next_observation"], batch["terminated"].squeeze(-1),
                           targets)
        clip_per_member(list(grads.values()), cfg.max_grad_norm)
        for p, gv in zip(params.values(), grads.values()):
            p.grad = gv
        optimiser.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(targets.values()), list(params.values()), cfg.tau)

    return timed(step, repeats)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="*", default=[1, 45, 1000])
    parser.add_argument("--json", help="also write the figures here")
    parser.add_argument("--allocator", choices=["kept", "glibc"], default="kept",
                        help="kept: freed memory kept for the next tensors, as training runs "
                             "(dogsheep_marl.training.allocator); glibc: the C library's own thresholds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as the training loop runs
    if args.allocator == "kept":
        keep_freed_memory()  # as the training loop does
    rows = []
    for members in args.members:
        repeats = max(2, 200 // members)
        dqn_ms, dqn_faults = core("dqn", members, repeats)
        vmap_ms = vmap_dqn(members, repeats)
        ddpg_ms, ddpg_faults = core("ddpg", members, max(2, repeats // 4))
        row = {"members": members, "dqn_core_ms": dqn_ms, "dqn_vmap_ms": vmap_ms, "ddpg_core_ms": ddpg_ms,
               "dqn_core_faults": dqn_faults, "ddpg_core_faults": ddpg_faults}
        row["dqn_vmap_over_core"] = row["dqn_vmap_ms"] / row["dqn_core_ms"]
        rows.append(row)
        print(f"{members:>5} members: DQN core {dqn_ms:.2f} ms, vmap {row['dqn_vmap_ms']:.2f} ms "
              f"({row['dqn_vmap_over_core']:.2f}x the core's); DDPG core {ddpg_ms:.2f} ms; "
              f"page faults per update: DQN {dqn_faults:,.1f}, DDPG {ddpg_faults:,.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                               "torch": torch.__version__, "allocator": args.allocator,
                                               "rows": rows}, indent=2))


if __name__ == "__main__":
    sys.exit(main())
