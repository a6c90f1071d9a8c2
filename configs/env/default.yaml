# The game (docs/rules.md; every field of dogsheep_marl.params.GameParams) and how it is
# run: the schema's (EnvSchema, dogsheep_marl/training/schema.py: each key's default).
# The model config sets sheep_action and timeout_reward.
defaults:
  - /schema/env@_here_: default
  - _self_
