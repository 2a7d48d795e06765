# rl_zoo3 hyperparameters of PPO for every registered robot, and the defaults of
# `pendular train-rl --algo ppo` (pendular.train.zoo reads this file; nothing else holds them).
#   python -m rl_zoo3.train --algo ppo --env pendular/Pendulum-v0 --gym-packages pendular_envs \
#       --conf-file train/zoo/ppo.yml --num-threads 1
# env_wrapper, Monitor and enjoy's reward: as in sac.yml.
#
# Pendulum and acrobot: the settings found with many envs on the native vector env (bench/RESULTS.md,
# "PPO with many envs on the native vector env"): 64 envs x n_steps 32 (2048 samples per update),
# batch 512, 10 epochs, gamma 0.99, gae_lambda 0.95, clip 0.2, gSDE (sde_sample_freq 4), learning
# rate rl_zoo3's lin_5e-4 (5e-4 decaying linearly to 0), training reward = reward_scale x the env's
# reward (0.005 pendulum, 0.002 acrobot) and the budgets of those runs (400k, 3M env steps).
# `pendular train-rl --vector native` trains on the same data (tested bit for bit), faster.
pendular/Pendulum-v0: &ppo_many_envs
  n_timesteps: 400000
  policy: 'MlpPolicy'
  n_envs: 64
  n_steps: 32
  batch_size: 512
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: lin_5e-4
  clip_range: 0.2
  use_sde: True
  sde_sample_freq: 4
  env_wrapper:
    - pendular.train.rl_wrappers.training_stack: {reward_scale: 0.005}

pendular/Acrobot-v0:
  <<: *ppo_many_envs
  n_timesteps: 3000000
  env_wrapper:
    - pendular.train.rl_wrappers.training_stack: {reward_scale: 0.002}

# The other robots: rl-baselines3-zoo's Pendulum-v1 PPO settings (4 envs, n_steps 1024, gSDE with
# sde_sample_freq 4, lr 1e-3, 10 epochs, gae_lambda 0.95, clip 0.2), with gamma 0.9 -> 0.98: 0.9
# looks ~10 steps ahead, 1 s at our dt, shorter than a swing-up (~2-3 s) and blind to the final cost.
pendular/Pendubot-v0: &ppo
  n_timesteps: 100000
  policy: 'MlpPolicy'
  n_envs: 4
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.98
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2
  use_sde: True
  sde_sample_freq: 4
  env_wrapper:
    - pendular.train.rl_wrappers.training_stack: {}

pendular/DoublePendulum-v0:
  <<: *ppo

pendular/CartPole-v0:
  <<: *ppo

pendular/Furuta-v0:
  <<: *ppo

pendular/NLinkPendulum-v0:
  <<: *ppo
