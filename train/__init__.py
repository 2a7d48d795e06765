"""Co-design, RL baselines, sweeps and the ``pendular`` command line."""
