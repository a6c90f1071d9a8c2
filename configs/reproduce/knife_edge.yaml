# The η = 4.5 knife-edge escapes (issue #28; docs/training.md, *η = 4.5*): can a network of the
# DDPG actor's width hold them, and does the learner find them? Beside the algorithm table's DDPG
# row and plain DAgger row at η = 4.5 (their budgets there), the imitation recipe that holds them:
# DAgger of the hold teacher by the [128, 128] actor fed Fourier features of the relative state
# (configs/imitation_knife_edge.yaml), and PPO started from it, 5 seeds, graded on 10,000 starts
# paired with the oracle.
#   python train/reproduce.py knife_edge                 # 17 min 23 s on this 2-core machine, cold cache (docs/algorithms.md)
name: knife_edge
kind: algorithms
speed_ratios: [4.5]
seeds: [0, 1, 2, 3, 4]
learners:
  ddpg:                      # the algorithm table's DDPG row
    model: ddpg
    overrides: [budget.train_episodes=160, budget.eval_every=16, model.noise_annealing_episodes=110]
  ppo_recipe:                # PPO started from the recipe's network of its seed (imitation pre-training, then RL):
    model: ppo_continuous    # exploration below the knife-edge's window (σ = e^-7), small steps, a KL stop;
    start_from: dagger_fourier   # graded at the end of its budget, not selected (docs/training.md, *η = 4.5*)
    overrides: [budget.train_episodes=1000, budget.eval_every=100, budget.select_best=false,
                model.observation=relative, "model.actor_fourier=[256,8]", "model.actor_hidden=[128,128]",
                model.init_log_std=-7, model.log_std_min=-7, model.actor_lr=1e-5, model.critic_lr=1e-3,
                model.target_kl=0.01]
imitation:
  dagger_ddpg: {method: dagger, sheep_action: continuous,   # the algorithm table's DAgger row (its budget there)
                overrides: [imitation.episodes=500, imitation.epochs=10, imitation.dagger_iterations=2,
                            imitation.dagger_episodes=250]}
  dagger_fourier: {method: dagger, sheep_action: continuous, config: imitation_knife_edge, overrides: []}
training:
  common: [budget=paper, budget.eval_episodes=10000, budget.periodic_eval_episodes=500, budget.checkpoint_every=0,
           budget.resolution_error=false, logger=none, logger.progress_bar=false]
  imitation: [imitation.eval_episodes=10000, imitation.resolution_error=false]
populations: null
ship_checkpoints: true       # every row's seed-0 runs (policy only) into checkpoints/
n_jobs: 2
launcher: local
