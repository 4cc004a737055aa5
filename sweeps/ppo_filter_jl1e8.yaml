# Issue 16: the filtered agent of p3 (RESULTS.md, PPO with Cartesian actions, the task-space
# observation and potential shaping, 500,000 policy steps on 4 envs, 100 evaluation seeds of 10 s
# episodes), trained again on seeds 0-4 with the joint-limit rows weighted 1e8, above the
# obstacle's 1e6: where the obstacle's CBF flees a distant obstacle into a joint limit (RESULTS.md,
# "The violations that are left"), the far obstacle's row gives way, not the limit's.
#   python -m scripts.sweep sweeps/ppo_filter_jl1e8.yaml --out runs/sweep_jl1e8 \
#       --cpus-per-trial 1            # add --resume to continue
algo: ppo
timesteps: 500000
eval_episodes: 100
eval_seed: 1000
scenario: default
n_envs: 4
normalize: true
checkpoint_freq: 50000
report_freq: 10000
filter_config: {slack_weight_joint_limits: 1.0e+8}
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
trials:
  - {filter: true, seed: 0}
  - {filter: true, seed: 1}
  - {filter: true, seed: 2}
  - {filter: true, seed: 3}
  - {filter: true, seed: 4}
