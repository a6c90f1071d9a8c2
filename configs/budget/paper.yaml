# The paper's budget (§6): 1,500 training episodes; the final grade on 10,000 episodes, whose
# first 500 are the paper's. Its sizes are the schema's (BudgetSchema, dogsheep_marl/training/schema.py).
defaults:
  - /schema/budget@_here_: default
  - _self_
select_best: true          # the final policy is the best periodic evaluation's (validation starts); false (the default): the last (the paper's protocol)
select_max_truncation: 0.01  # select_best keeps a policy that times out on more than 1% of the validation starts only while no other is at hand (the grade's time-out check)
