# A quick check that everything runs (not a result).
defaults:
  - /schema/budget@_here_: default
  - _self_
train_episodes: 100
eval_episodes: 200
eval_every: 50
periodic_eval_episodes: 200
checkpoint_every: 50
resolution_error: false      # no fine-resolution solve of the DP's error
