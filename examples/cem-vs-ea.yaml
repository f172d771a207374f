# An experiment putting the example plugin `cem` next to the built-in EA on the
# double pendulum. Run with:  locobench run examples/cem-vs-ea.yaml --profile smoke
name: cem-vs-ea
description: The example CEM plugin against the built-in EA on the thesis double pendulum.
tasks: [thesis/double_pendulum]
methods:
  - method: ea
  - method: cem               # the entry point of examples/locobench-cem
    config: {population: 16}
seeds: 3
profiles:
  smoke:
    budget: {env_steps: 20000, eval_every: 5000, eval_episodes: 2}
  quick:
    budget: {env_steps: 300000, eval_every: 20000, eval_episodes: 5}
  thesis:
    budget: {env_steps: 3000000, eval_every: 50000, eval_episodes: 10}
