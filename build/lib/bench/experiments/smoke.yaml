# A minutes-long sanity matrix for CI and for checking an install: the cheapest
# thesis task plus a Gymnasium reference task, the thesis methods and one SB3
# baseline, 2 seeds, tiny budgets (nothing learns much; it exercises every path).
#   locobench run smoke --profile smoke
name: smoke
description: CI sanity matrix on the double pendulum and gym/InvertedPendulum-v5.
tasks: [thesis/double_pendulum, gym/InvertedPendulum-v5]
methods:
  - {method: ea, tasks: [thesis/double_pendulum]}  # the EA needs a thesis Body
  - {method: ppo}
  - {method: sb3_ppo}
seeds: 2
profiles:
  smoke:
    budget: {env_steps: 10_000, eval_every: 5_000, eval_episodes: 2}
