# SAC with and without the safety filter, 5 seeds each, 60,000 policy steps per trial:
#   python -m scripts.sweep sweeps/sac_filter_5seeds.yaml --out runs/sweep_sac_filter
#   python -m scripts.sweep sweeps/sac_filter_5seeds.yaml --out runs/sweep_sac_filter --resume
# (the schema: README, "Sweeps")
algo: sac
timesteps: 60000
eval_episodes: 50
eval_seed: 1000
scenario: default
checkpoint_freq: 5000
report_freq: 2000
grid:
  filter: [true, false]
  seed: [0, 1, 2, 3, 4]
