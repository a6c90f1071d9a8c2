"""Train Stable-Baselines3's DQN sheep on the native vector env, then grade it.

    pip install -e ".[sb3]"
    python examples/sb3_dqn.py --frames 21400 --num-envs 8 --speed-ratio 2 --seed 0

SB3 2.x does not take a ``gymnasium.vector.VectorEnv``, so the vector env is
wrapped in :func:`dogsheep_marl.adapters.sb3_vec_env`, a thin SB3 ``VecEnv``
(it only moves the autoreset to the step a game ends, as SB3 expects).
Hyperparameters follow ``configs/model/dqn.yaml`` (the project's DQN) where SB3
has them. The grade is ``dogsheep_marl.grade``: the sheep and the oracle on the
same 10,000 canonical starts (docs/gymnasium.md, "Grading your own policy").
"""

import argparse
import json
import time

import gymnasium
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback

import dogsheep_marl
from dogsheep_marl import grading
from dogsheep_marl.adapters import sb3_vec_env

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--frames", type=int, default=21_400, help="environment steps, all games together "
                    "(default: what the project's DQN takes for the paper's 1,500 episodes at eta = 2)")
parser.add_argument("--num-envs", type=int, default=8)
parser.add_argument("--speed-ratio", type=float, default=2.0)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--eval-episodes", type=int, default=10_000)
parser.add_argument("--json", help="also write the grade (and the training's frames, episodes, seconds) here")
args = parser.parse_args()
torch.set_num_threads(1)
game = dict(speed_ratio=args.speed_ratio, sheep_action="attenuated")

envs = gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", num_envs=args.num_envs,
                          vectorization_mode="vector_entry_point", **game)
n = args.num_envs
model = DQN("MlpPolicy", sb3_vec_env(envs), seed=args.seed, policy_kwargs=dict(net_arch=[64, 64]),
            learning_rate=1e-3, buffer_size=10_000, learning_starts=500, batch_size=64, gamma=0.95,
            train_freq=1, gradient_steps=-1,  # one gradient step per frame, as the project's DQN
            tau=1 - 0.99**n, target_update_interval=n,  # n of the project's tau = 0.01 updates, every n frames
            exploration_initial_eps=0.9, exploration_final_eps=0.01,
            exploration_fraction=2 / 3)  # as the project anneals over 1,000 of its 1,500 episodes


class Episodes(BaseCallback):
    """Counts the training episodes that finish."""

    count = 0

    def _on_step(self):
        Episodes.count += int(self.locals["dones"].sum())
        return True


start = time.perf_counter()
model.learn(total_timesteps=args.frames, callback=Episodes())
seconds = time.perf_counter() - start
print(f"trained {model.num_timesteps:,} frames, {Episodes.count:,} episodes in {seconds:.1f} s "
      f"({model.num_timesteps / seconds:,.0f} frames/s)")

g = dogsheep_marl.grade(model, episodes=args.eval_episodes, seed=0, **game)
print("\n".join(grading.format_grade(g)))
if args.json:
    with open(args.json, "w") as f:
        json.dump({"train_frames": model.num_timesteps, "train_episodes": Episodes.count, "updates": model._n_updates,
                   "train_seconds": seconds, "args": vars(args), "grade": g}, f, indent=1)
