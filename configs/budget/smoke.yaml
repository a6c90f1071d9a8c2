# A quick check that everything runs (not a result).
train_episodes: 100
eval_episodes: 200
eval_every: 50
periodic_eval_episodes: 200
checkpoint_every: 50
log_every: 10
resolution_error: false      # the final grade also solves the oracle at the fine resolution to give the DP's error
