# The thesis matrix (Kammerland & Hjohlman 2018, chapter 5): four bodies x the
# thesis's methods (EA with FFNN and RNN policies, PPO, the EA->PPO hybrid) plus
# the SB3 baselines, 5 seeds (the thesis averages 5 runs).
#
#   locobench run thesis --profile smoke    # CI, a few minutes
#   locobench run thesis --profile quick    # `make reproduce`, < 2 h on a 2-core machine
#   locobench run thesis --profile thesis   # appendix B budgets, a Ray cluster (--backend ray)
#
# Budgets count every environment step a method takes (EA individuals, the
# hybrid's EA phase and burn-in included). `method_scale` multiplies a row's
# env_steps, eval_every and wall_s (every row keeps the same number of
# evaluation points).
name: thesis
description: >-
  Thesis chapter 5 matrix: EA (FFNN, RNN), PPO, hybrid EA->PPO and SB3 PPO/SAC on the
  double pendulum, walker2d, quadruped and humanoid, 5 seeds (the quick profile's two
  double-pendulum rows: 10 other seeds).
tasks: [thesis/double_pendulum, thesis/walker2d, thesis/quadruped, thesis/humanoid]
methods:
  - {method: ea, label: ea, config: {policy: ffnn}}
  # Figure 6.2: the same EA with a 16-unit tanh recurrent layer, on walker2d.
  - {method: ea, label: ea_rnn, config: {policy: rnn}, tasks: [thesis/walker2d]}
  - {method: ppo, label: ppo}
  # Figure 5.5's protocol (algorithms/hybrid.py): the EA phase, then every candidate a PPO-length
  # run. `each` gives each of the 5 candidates (1 - 0.6) / 5 = 8% of the row's budget, so the
  # profiles scale the hybrid row by 12.5 (method_scale): every candidate gets exactly plain PPO's
  # budget, and the leaderboard shows the 12.5x the hybrid spent (EA phase, 5 PPO runs, validation).
  - {method: hybrid, label: hybrid, config: {candidate_budget: each, ea_fraction: 0.6}}
  - {method: sb3_ppo, label: sb3_ppo}
  # learning_starts 1000 (SB3 default 100, rl-zoo 10000) so short profiles still train.
  - {method: sb3_sac, label: sb3_sac, config: {learning_starts: 1000}}
# The seeds a profile may draw from: the thesis profile runs 0-4 (the thesis averages 5 runs); the
# quick profile's two double-pendulum rows run 5-14 (see there).
seeds: 15

profiles:
  # ---------------------------------------------------------------------------
  # thesis: appendix B. `env_steps: appendix_b` is each task's PPO_max_iterations x
  # PPO_traj_per_batch x max timesteps per trajectory (an upper bound: trajectories that end
  # early are shorter), the same for every thesis method on a task; the numbers live in one
  # place, algorithms/ppo.py APPENDIX_B (`locobench plan thesis --profile thesis` prints them).
  # 200 evaluation points per run (eval_every = budget / 200), 10 episodes each.
  # SAC (not in the thesis) at 1e9 steps would take years at ~50 steps/s; it gets
  # 0.3% of the budget (~2.9M steps on walker2d, the usual SAC scale).
  thesis:
    seeds: 5
    budget: {env_steps: appendix_b, eval_points: 200, eval_episodes: 10}
    method_scale: {sb3_sac: 0.003, hybrid: 12.5}

  # ---------------------------------------------------------------------------
  # quick: `make reproduce`, the whole matrix within 2 hours on a 2-core machine, spent where a
  # claim can be decided. Of the 11 claims (bench/analysis/claims.py) only the two double-pendulum
  # ones can be decided below the thesis budget: "both reach the maximum" is decided positively at
  # any budget once every seed's final return is there, and "the EA needs fewer env steps" once the
  # faster side reached. Every other claim speaks of the long run and needs >= 50% of appendix B's
  # budget (480M-1.28G env steps per run, see `locobench plan thesis --profile thesis`), which no
  # 2-hour profile has; those cells run 3 seeds at short budgets so that every figure and table of
  # the report is drawn, and the report names what each of their claims needs.
  #
  # The two double-pendulum rows (cells below) get 10 seeds and budgets from measured learning
  # curves (appendix-B hyper-parameters, this machine):
  #   EA  : 95% of max_return (6840 of 7200) at 3.2M env steps, 39 s (seed 0, issue 15 probe)
  #   PPO : 95% at 9.03M env steps, iteration 1453 of 5000, lr 1e-4 (seed 0, tests/test_ppo.py, slow)
  # Budgets ~2.2-2.5x those points: EA 8M, PPO 20M. Seed count from a pilot: `make reproduce` at
  # ddf0fff ran these rows on seeds 0-4 (34 min 36 s from a fresh clone). Both reached the maximum
  # (decided), but "the EA needs fewer env steps" stayed undecided: steps to 95% EA 3.3M/2.1M/1.0M/
  # 5.6M/2.6M, PPO 9.0M/8.0M/8.0M/4.5M/3.0M, P(EA faster) 0.88 [0.60, 1.00], exact Mann-Whitney
  # p = 0.056 (5 vs 5 cannot go lower than p = 0.008 and these overlap). At that effect size 10 vs 10
  # gives p ~ 0.004 (normal approximation), so the confirmatory rows run 10 seeds, and new ones
  # (5-14): the pilot's seeds, having been looked at, are not reused for the verdict.
  # Deviation from the thesis, named: the two rows get different budgets (the thesis gives every
  # method the same budget on a task); neither claim compares final returns at equal budget (one
  # compares steps-to-reach, where a run that never reaches is censored at its own last evaluation,
  # the other each method against the maximum), and the leaderboard also ranks every row at the
  # largest env-step count all rows reached (8M here).
  # Both rows are evaluated every 250k env steps, so steps-to-reach is read at the same resolution on
  # either side (the claim reads every run on one grid of the coarsest interval and reports the bound).
  # Hyper-parameters: appendix B throughout (the methods' defaults); the only change from them is
  # sb3_sac's learning_starts (see the method list).
  #
  # The rest, base budget per task (150k, 150k, 120k, 90k env steps) x method_scale: the hybrid
  # 12.5x (candidate_budget each: every candidate gets plain PPO's budget), sb3_ppo 0.25x, sb3_sac
  # 0.015x (one gradient update per env step). Cost: `locobench plan thesis --profile quick`
  # (rates measured by `locobench perf rates`, bench/experiments/rates.json); the measured
  # wall time of `make reproduce` is in the README.
  quick:
    seeds: 3
    budget: {env_steps: 150_000, eval_every: 30_000, eval_episodes: 5}
    task_budgets:
      thesis/double_pendulum: {eval_episodes: 3}
      thesis/quadruped: {env_steps: 120_000, eval_every: 24_000}
      thesis/humanoid: {env_steps: 90_000, eval_every: 18_000}
    method_scale: {sb3_ppo: 0.25, sb3_sac: 0.015, hybrid: 12.5}
    cells:
      - {task: thesis/double_pendulum, methods: [ea], seeds: [5, 6, 7, 8, 9, 10, 11, 12, 13, 14], env_steps: 8_000_000,
         eval_every: 250_000, eval_episodes: 3,
         why: "claims 5.1 (max) and fig 5.2 (EA faster): 10 new seeds after a 5-seed pilot, ~2.5x the measured 3.2M steps to 95%"}
      - {task: thesis/double_pendulum, methods: [ppo], seeds: [5, 6, 7, 8, 9, 10, 11, 12, 13, 14], env_steps: 20_000_000,
         eval_every: 250_000, eval_episodes: 3,
         why: "claims 5.1 (max) and fig 5.2 (EA faster): 10 new seeds after a 5-seed pilot, ~2.2x the measured 9.03M steps to 95%"}

  # ---------------------------------------------------------------------------
  # smoke: CI, a few minutes: 2 tasks x 3 methods x 2 seeds = 12 runs at 20k steps
  # (sb3_ppo 10k): ~ (1 + 9 + 17) s per task and seed at the rates above,
  # plus ~2 s start-up per run -> ~3 min with --jobs 1, less with --jobs 2.
  # The hybrid is not in smoke: one appendix-B EA generation alone may take 128 x 6000 (double
  # pendulum) or 128 x 2000 (walker2d) steps, far beyond a smoke budget; tests/test_hybrid.py and
  # tests/test_golden.py run it on small configs.
  smoke:
    tasks: [thesis/double_pendulum, thesis/walker2d]
    methods: [ea, ppo, sb3_ppo]
    seeds: 2
    budget: {env_steps: 20_000, eval_every: 10_000, eval_episodes: 2}
    method_scale: {sb3_ppo: 0.5}
