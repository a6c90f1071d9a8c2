# The paper's budget (§6): 1,500 training episodes, 500 evaluation episodes.
train_episodes: 1500
eval_episodes: 500          # final greedy evaluation (canonical protocol)
eval_every: 100             # training episodes between greedy evaluations (0: none)
periodic_eval_episodes: 500
checkpoint_every: 250       # training episodes between checkpoints (0: only the final one)
log_every: 10               # training episodes between log rows
