# Self-play's budget: training episodes shared by both sides, gradings every eval_every.
train_episodes: 3000
eval_episodes: 10000        # the final grade (dogsheep_marl.grading; its first 500 are the paper's figure)
eval_every: 250             # training episodes between gradings (0: none)
periodic_eval_episodes: 2000     # each grading; least_exploitable chooses the sheep on this many validation starts
checkpoint_every: 500       # training episodes between dog.pt/sheep.pt (0: only the final ones)
log_every: 10
resolution_error: true      # the final grade also solves the oracle at the fine resolution to give the DP's error
