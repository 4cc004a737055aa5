# rl-zoo3 hyperparameters of CollabUR10eSafe-v0 (the environment, the filter with
# agents.RL_FILTER_CONFIG and ActionRepeat(10): the policy at 50 Hz); the choices of
# agents.training.DEFAULT_HYPERPARAMS["sac"]. rl-zoo3's Monitor wraps the registered stack, so it
# sits outside the repeat (episode lengths in policy steps, 500 for 10 s), and the safety callback
# logs safety/* (see agents/callbacks.py). From the repository root:
#
#   python -m rl_zoo3.train --algo sac --env CollabUR10eSafe-v0 --gym-packages envs \
#       --conf-file agents/hyperparams/sac.yml --seed 0 --device cpu --tensorboard-log runs/zoo_tb
#   python -m scripts.evaluate --model logs/sac/CollabUR10eSafe-v0_1 --episodes 20
CollabUR10eSafe-v0:
  n_timesteps: !!float 6e4
  policy: 'MlpPolicy'
  learning_starts: 1000
  policy_kwargs: "dict(net_arch=[128, 128])"
  callback: agents.callbacks.SafetyLoggingCallback
