"""Game-steps per second of the batched env, against the bare arithmetic and VMAS.

For each N it times, with random actions made before the clock starts and one
torch thread:

* ``bare``: the env's arithmetic without TorchRL — the same ``rules`` calls on
  the same tensors (deflection, step, the float32 observation, rewards, done
  flags, the restart of ended games with their birth region and observation),
  without tensordicts, specs, action checks or the second group's copies. This
  is the ceiling.
* ``env``: ``BatchedDogSheepEnv.step_and_maybe_reset``, what TorchRL's
  collectors and ``rollout(break_when_any_done=False)`` call each step (a step,
  ``step_mdp`` and the restart of ended games).
* ``vmas``: VMAS ``simple_tag`` (its default 4 agents, continuous actions, no
  episode end) on the CPU through ``torchrl.envs.VmasEnv.step_and_maybe_reset``,
  and ``vmas raw``: VMAS's own ``env.step``. Skipped, with a message, when
  ``vmas`` is not installed.

A game-step is one step of one game (N per call). Each figure is the best of
``--repeats`` timed runs, taken in turns so that a burst of load on a shared
machine hits every column alike. ``--clock cpu`` times with the thread's CPU
time instead of the wall clock, which leaves out the time other processes hold
the core (but not what they do to the caches).

Run: ``python benchmarks/batched_env_speed.py [--sizes 1 256 4096 65536]``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import time
import warnings

import torch

from dogsheep_marl import rules
from dogsheep_marl.rules import region
from dogsheep_marl.envs.batched import BatchedDogSheepEnv, float32_columns
from dogsheep_marl.ops import torch_ops
from dogsheep_marl.params import GameParams

SIZES = (1, 256, 4096, 65536)
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
clock = CLOCKS["wall"]
DTYPES = {"float64": torch.float64, "float32": torch.float32}


def steps_for(n: int, seconds: float, per_game_step_s: float = 1e-7, per_call_s: float = 5e-4) -> int:
    """Roughly how many calls fill ``seconds``, from a coarse cost model."""
    return max(3, int(seconds / (per_call_s + n * per_game_step_s)))


class BareLoop:
    """The batched env's arithmetic, from ``rules``, on plain tensors."""

    def __init__(self, n: int, p: GameParams, dtype: torch.dtype, seed: int = 0):
        self.p, self.dtype, self.xp = p, dtype, torch_ops()
        self.rng = torch.Generator().manual_seed(seed)
        u = torch.rand((3, n), generator=self.rng, dtype=dtype)
        self.rs, self.theta_s, self.theta_d = rules.start_from_uniforms(u[0], u[1], u[2], p, self.xp)
        self.t = torch.zeros(n, dtype=dtype)
        self.r_birth = self.rs.clone()
        self.birth_region = region(self.rs, rules.relative_angle(self.theta_s, self.theta_d, self.xp), p, self.xp)

    def features(self, rs, theta_s, theta_d, t, r_birth):
        dtheta = rules.relative_angle(theta_s, theta_d, self.xp)
        return float32_columns(rules.observation(rs, dtheta, t, r_birth, self.p, self.xp))

    def step(self, dog, sheep):
        p, xp = self.p, self.xp
        dog, sheep = dog.reshape(-1).to(self.dtype), sheep.reshape(-1).to(self.dtype)
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, xp)
        delta = rules.sheep_deflection(sheep, self.rs, dtheta, p, xp)
        frac = rules.dog_arc_fraction(dog, p, xp)
        self.rs, self.theta_s, self.theta_d, self.t, code, reward = rules.step(
            self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, delta, frac, p, xp
        )
        obs = self.features(self.rs, self.theta_s, self.theta_d, self.t, self.r_birth)
        reward = reward.to(torch.float32)
        done = code != 0
        ended = done.nonzero().squeeze(-1)
        if ended.numel():
            u = torch.rand((3, ended.numel()), generator=self.rng, dtype=self.dtype)
            rs, theta_s, theta_d = rules.start_from_uniforms(u[0], u[1], u[2], p, xp)
            for name, value in (("rs", rs), ("theta_s", theta_s), ("theta_d", theta_d), ("t", 0.0), ("r_birth", rs)):
                getattr(self, name)[ended] = value
            self.birth_region[ended] = region(rs, rules.relative_angle(theta_s, theta_d, xp), p, xp)
            obs = obs.clone()
            obs[ended] = self.features(rs, theta_s, theta_d, self.t[ended], rs)
        return obs, reward, done


def random_actions(env: BatchedDogSheepEnv, steps: int, seed: int = 1):
    """``steps`` random action tensordicts for ``env``, drawn from its action spec."""
    torch.manual_seed(seed)
    return [env.full_action_spec.rand() for _ in range(steps)]


def time_bare(n, p, dtype, actions):
    loop = BareLoop(n, p, dtype)
    pairs = [(a["dog", "action"], a["sheep", "action"]) for a in actions]
    loop.step(*pairs[0])
    start = clock()
    for dog, sheep in pairs:
        loop.step(dog, sheep)
    return n * len(pairs) / (clock() - start)


def env_loop(env, actions, td):
    for a in actions:
        td.update(a)
        _, td = env.step_and_maybe_reset(td)
    return td


def time_env(env, actions):
    td = env_loop(env, actions[:2], env.reset())
    start = clock()
    env_loop(env, actions, td)
    return env.batch_size.numel() * len(actions) / (clock() - start)


def vmas_timers(n: int, steps: int):
    """``(torchrl_timer, raw_timer)`` for VMAS simple_tag with N games, or ``None``."""
    try:
        import vmas
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped = VmasEnv("simple_tag", num_envs=n, device="cpu", continuous_actions=True, seed=0)
        raw = vmas.make_env("simple_tag", num_envs=n, device="cpu", continuous_actions=True, seed=0)
    torch.manual_seed(2)
    wrapped_actions = [wrapped.full_action_spec.rand() for _ in range(steps)]
    raw_actions = [[raw.get_random_action(agent) for agent in raw.agents] for _ in range(steps)]
    raw.reset()

    def time_wrapped():
        return time_env(wrapped, wrapped_actions)

    def time_raw():
        raw.step(raw_actions[0])
        start = clock()
        for a in raw_actions:
            raw.step(a)
        return n * steps / (clock() - start)

    return time_wrapped, time_raw


def fmt(rate):
    return "—" if rate is None else f"{rate:,.0f}"


def ratio(a, b):
    return "—" if a is None or b is None else f"{a / b:.1%}" if a < b else f"{a / b:.2f}x"


def profile_env(n, p_kwargs, dtype, seconds):
    env = BatchedDogSheepEnv(n, seed=0, dtype=dtype, **p_kwargs)
    actions = random_actions(env, steps_for(n, seconds))
    td = env_loop(env, actions[:2], env.reset())
    profiler = cProfile.Profile()
    profiler.enable()
    env_loop(env, actions, td)
    profiler.disable()
    pstats.Stats(profiler).sort_stats("tottime").print_stats(25)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="the N to time")
    parser.add_argument("--dtype", choices=sorted(DTYPES), default="float64", help="the env's state dtype")
    parser.add_argument("--seconds", type=float, default=0.5, help="rough length of one timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per figure; the best is kept")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="wall clock or the thread's CPU time")
    parser.add_argument("--no-vmas", action="store_true", help="skip VMAS even if installed")
    parser.add_argument("--profile", type=int, metavar="N", help="instead, profile the env's loop at this N")
    args = parser.parse_args()
    torch.set_num_threads(1)
    global clock
    clock = CLOCKS[args.clock]
    dtype = DTYPES[args.dtype]
    p_kwargs = {}  # the paper's main experiment: continuous dog, attenuated sheep
    if args.profile:
        profile_env(args.profile, p_kwargs, dtype, args.seconds)
        return
    print(
        f"torch {torch.__version__}, 1 thread, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; state {args.dtype}; {args.clock} clock; "
        f"env = BatchedDogSheepEnv.step_and_maybe_reset"
    )
    if args.no_vmas:
        print("VMAS: skipped (--no-vmas)")
    rows = []
    for n in args.sizes:
        env = BatchedDogSheepEnv(n, seed=0, dtype=dtype, **p_kwargs)
        steps = steps_for(n, args.seconds)
        actions = random_actions(env, steps)
        timers = {
            "bare": lambda: time_bare(n, env.params, dtype, actions),
            "env": lambda: time_env(env, actions),
        }
        vmas = None if args.no_vmas else vmas_timers(n, steps_for(n, args.seconds, per_game_step_s=1e-5))
        if vmas is None and not args.no_vmas and n == args.sizes[0]:
            print("VMAS: not installed, skipped (pip install vmas to compare)")
        if vmas is not None:
            timers["vmas"], timers["vmas raw"] = vmas
        best = dict.fromkeys(timers, 0.0)
        for _ in range(args.repeats):
            for name, timer in timers.items():
                best[name] = max(best[name], timer())
        rows.append((n, best.get("bare"), best.get("env"), best.get("vmas"), best.get("vmas raw")))
        print(f"  N={n}: " + ", ".join(f"{k} {fmt(v)}" for k, v in best.items()), flush=True)
    header = ("N", "bare /s", "env /s", "env/bare", "VMAS /s", "env/VMAS", "VMAS raw /s", "env/VMAS raw")
    print("\n| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    for n, bare, env_rate, vmas, vmas_raw in rows:
        cells = (f"{n:,}", fmt(bare), fmt(env_rate), ratio(env_rate, bare), fmt(vmas), ratio(env_rate, vmas),
                 fmt(vmas_raw), ratio(env_rate, vmas_raw))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
