# Imitation of the oracle (behaviour cloning, DAgger) against the scripted dog: not RL, the
# representational ceiling of the RL learners' policy networks (docs/training.md, *Imitation*).
#   python train/imitation.py                                   # BC, DQN's Q-network, attenuated set, eta 2
#   python train/imitation.py imitation.method=dagger env.speed_ratio=4
#   python train/imitation.py env.sheep_action=continuous       # DDPG's actor
#   python train/imitation.py imitation.hidden=[16,16]          # another width
# Every key's default and type: dogsheep_marl/training/imitation.py (ImitationSchema, ImitationRunSchema).
defaults:
  - env: default
  - /schema/imitation@imitation: default
  - /schema/imitation_run@_here_: default  # seed, eval_seed, num_threads, run_dir, overwrite
  - override hydra/job_logging: stdout
  - _self_
env:
  sheep_action: attenuated  # DQN's (configs/model/dqn.yaml); the rewards do not matter to imitation
  timeout_reward: true

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: .
    subdir: ${run_dir}
  job:
    chdir: false
  output_subdir: null
