# Self-play's budget: training episodes shared by both sides, gradings every eval_every.
train_episodes: 3000
eval_episodes: 2000         # final grading of both sides (canonical protocol)
eval_every: 250             # training episodes between gradings (0: none)
periodic_eval_episodes: 500
checkpoint_every: 500       # training episodes between dog.pt/sheep.pt (0: only the final ones)
log_every: 10
