# The paper's budget (§6): 1,500 training episodes; the final grade on 10,000 episodes, whose first 500 are the paper's.
train_episodes: 1500
eval_episodes: 10000        # the final grade (dogsheep_marl.grading; its first 500 are the paper's figure)
eval_every: 100             # training episodes between greedy evaluations (0: none)
periodic_eval_episodes: 2000  # on validation starts, never the final grade's (a policy selected on them is graded on others)
checkpoint_every: 250       # training episodes between checkpoints (0: only the final one)
log_every: 10               # training episodes between log rows
resolution_error: true      # the final grade also solves the oracle at the fine resolution to give the DP's error
select_best: true          # the final policy is the best periodic evaluation's (validation starts); false: the last (the paper's protocol)
select_max_truncation: 0.01  # select_best keeps a policy that times out on more than 1% of the validation starts only while no other is at hand (the grade's time-out check)
