# Issue 16's next runs: PPO with Cartesian actions, the task-space observation and potential
# shaping (RESULTS.md, "The configuration of p3"), with and without the filter, 5 seeds each,
# 500,000 policy steps per trial on 4 envs, evaluated on 100 seeds of 10 s episodes:
#   python -m scripts.sweep sweeps/ppo_cartesian_5seeds.yaml --out runs/sweep_ppo_cartesian \
#       --cpus-per-trial 2
#   python -m scripts.sweep sweeps/ppo_cartesian_5seeds.yaml --out runs/sweep_ppo_cartesian \
#       --cpus-per-trial 2 --resume
# (the schema: README, "Sweeps")
algo: ppo
timesteps: 500000
eval_episodes: 100
eval_seed: 1000
scenario: default
n_envs: 4
normalize: true
checkpoint_freq: 50000
report_freq: 10000
env:
  action_mode: cartesian
  observation: task
  shaping_potential: 100.0
  gamma: 0.98
  env_kwargs: {max_episode_steps: 1500}   # 3 s training episodes; evaluation runs 10 s
hyperparams:
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  policy_kwargs: {net_arch: [128, 128], log_std_init: -0.5}
grid:
  filter: [true, false]
  seed: [0, 1, 2, 3, 4]
