# Self-play's budget: training episodes shared by both sides, gradings every eval_every.
# The rest is the schema's (BudgetSchema): 10,000 episodes in the final grade, 2,000 in each grading.
defaults:
  - /schema/budget@_here_: default
  - _self_
train_episodes: 3000
eval_every: 250             # training episodes between gradings (0: none)
checkpoint_every: 500       # training episodes between dog.pt/sheep.pt (0: only the final ones)
