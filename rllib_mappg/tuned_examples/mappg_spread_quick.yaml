# A short but real MAPPG run for a laptop (README quick start): Spread with 3 agents,
# ~100k env steps, a few minutes on 2 cores. mappg_spread.yaml with a smaller train
# batch (1600 env steps, half of the official 3200) for more updates per minute, and
# t_k annealed over this short budget; everything else (networks, recurrent critic,
# Adam eps, the finite-horizon rule, the aux phase) is mappg_spread.yaml's.
mappg-spread-3-quick:
  base: mappg_spread.yaml
  stop:
    num_env_steps_sampled_lifetime: 100000
  config:
    train_batch_size_per_learner: 1600
    md_anneal_timesteps: 100000
