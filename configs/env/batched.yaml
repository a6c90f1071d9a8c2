# The same game, N at once in dogsheep_marl.envs.batched.BatchedDogSheepEnv.
defaults:
  - default
  - _self_
backend: batched
num_envs: 10          # collector.frames_per_batch must be a multiple of it
