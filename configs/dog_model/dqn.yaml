# @package _global_
# A DQN dog on the discrete dog actions (stay, +1, -1), learning in self-play: the
# schema's (DQNDogModelSchema, dogsheep_marl/training/schema.py): the paper's DQN sheep's
# machinery and values (configs/model/dqn.yaml), observation: relative (the policy reads
# only (rs, dtheta), so the oracle's best response to it is exact; full: all 7 features).
defaults:
  - /schema/dog_model@dog_model: dqn
  - _self_
env:
  dog_action: discrete
