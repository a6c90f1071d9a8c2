# The game (docs/rules.md; every field of dogsheep_marl.params.GameParams) and
# how it is run. The model config sets sheep_action and timeout_reward.
backend: pettingzoo   # pettingzoo: PettingZooWrapper(dogsheep_v0.parallel_env); batched: BatchedDogSheepEnv
num_envs: 1           # games stepped at once (batched backend only)
dog: scripted         # the dog's policy: scripted (eq. 11) or checkpoint:PATH
radius: 200.0
dog_speed: 16.0
speed_ratio: 2.0
dog_size: 10.0
sheep_size: 10.0
max_cycles: 500
sheep_action: attenuated
fixed_deflection: 0.7853981633974483   # pi/4
n_deflections: 181
dog_action: continuous
timeout_reward: true
timeout_scale: 0.06666666666666667     # 1/15
sheep_spawn: uniform_radius
