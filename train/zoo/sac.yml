# rl_zoo3 hyperparameters of SAC for every registered robot, and the defaults of
# `pendular train-rl --algo sac` (pendular.train.zoo reads this file; nothing else holds them).
# rl-baselines3-zoo's Pendulum-v1 SAC settings (lr 1e-3, SB3's defaults otherwise), unchanged.
#   python -m rl_zoo3.train --algo sac --env pendular/Pendulum-v0 --gym-packages pendular_envs \
#       --conf-file train/zoo/sac.yml --num-threads 1
# The env_wrapper is train-rl's training stack (features, terminal horizon, unit actions, reward x 0.1,
# divergence guard); its keywords are WrapperConfig fields, train-rl's wrapper defaults for the env
# (a --velocity-limit ... given to train-rl overrides them). The stack lifts rl_zoo3's Monitor above
# its guards, so its ep_rew_mean is -J of the task (plus a guard's penalty where one ended the
# episode) and its periodic evaluation ends on every robot; rl_zoo3.enjoy prints the training
# reward (0.1 x -J); `pendular evaluate --agents logs/sac/pendular-Pendulum-v0_1` scores J itself.
pendular/Pendulum-v0: &sac
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  gamma: 0.99
  n_envs: 1
  env_wrapper:
    - pendular.train.rl_wrappers.training_stack: {}

pendular/Acrobot-v0:
  <<: *sac

pendular/Pendubot-v0:
  <<: *sac

pendular/DoublePendulum-v0:
  <<: *sac

pendular/CartPole-v0:
  <<: *sac

pendular/Furuta-v0:
  <<: *sac

pendular/NLinkPendulum-v0:
  <<: *sac
