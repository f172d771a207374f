# The thesis matrix (Kammerland & Hjohlman 2018, chapter 5): four bodies x the
# thesis's methods (EA with FFNN and RNN policies, PPO, the EA->PPO hybrid) plus
# the SB3 baselines, 5 seeds (the thesis averages 5 runs).
#
#   locobench run thesis --profile smoke    # CI, a few minutes
#   locobench run thesis --profile quick    # `make reproduce`, ~2 h on a 2-core machine
#   locobench run thesis --profile thesis   # appendix B budgets, a Ray cluster (--backend ray)
#
# Budgets count every environment step a method takes (EA individuals, the
# hybrid's EA phase and burn-in included). `method_scale` multiplies a row's
# env_steps, eval_every and wall_s (every row keeps the same number of
# evaluation points).
name: thesis
description: >-
  Thesis chapter 5 matrix: EA (FFNN, RNN), PPO, hybrid EA->PPO and SB3 PPO/SAC on the
  double pendulum, walker2d, quadruped and humanoid, 5 seeds.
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
seeds: 5

profiles:
  # ---------------------------------------------------------------------------
  # thesis: appendix B. Budget = PPO_max_iterations x PPO_traj_per_batch x
  # max timesteps per trajectory (an upper bound: trajectories that end early are
  # shorter), the same for every thesis method on a task:
  #   double pendulum (B.1):  5000 x 16 x 6000 =   480,000,000
  #   walker2d        (B.2): 15000 x 32 x 2000 =   960,000,000
  #   quadruped       (B.3): 12000 x 32 x 2500 =   960,000,000
  #   humanoid        (B.4): 40000 x 32 x 2000 = 2,560,000,000
  #     (table B.4 lists 2000 simulated steps; the task's 10 s horizon is 2500)
  # 200 evaluation points per run (eval_every = budget / 200), 10 episodes each.
  # SAC (not in the thesis) at 1e9 steps would take years at ~50 steps/s; it gets
  # 0.3% of the budget (~2.9M steps on walker2d, the usual SAC scale).
  thesis:
    budget: {env_steps: 960_000_000, eval_every: 4_800_000, eval_episodes: 10}
    task_budgets:
      thesis/double_pendulum: {env_steps: 480_000_000, eval_every: 2_400_000}
      thesis/humanoid: {env_steps: 2_560_000_000, eval_every: 12_800_000}
    method_scale: {sb3_sac: 0.003, hybrid: 12.5}

  # ---------------------------------------------------------------------------
  # quick: the whole matrix within 2 hours on a 2-core machine (`make reproduce`).
  # Measured here (2 cores; `locobench run ... --jobs 1`, one run using the whole
  # machine; env_steps / wall_s from provenance.json, start-up and evaluation
  # included), env steps/s:
  #                  ea     ea_rnn  ppo    hybrid  sb3_ppo  sb3_sac (s/update)
  #   double_pend    74k      -     7.0k   3.4k    0.84k    0.040
  #   walker2d       19.8k  18.3k   9.0k   2.5k    0.59k    0.030
  #   quadruped      22k      -     7.2k   1.5k*   0.66k    0.024
  #   humanoid       9.1k     -     5.8k   1.7k    0.86k    0.034
  #   (* the 60k-step probe was all EA phase; PPO's rate assumed)
  # The ppo column is from `locobench perf ppo --task thesis/<task> --json --sb3-steps 4096`
  # (steps_per_s: 200k env steps at appendix B settings, whole-trajectory batches on the batched
  # vector env with 2 workers, learner included, evaluation and start-up excluded), ppo VERSION 2,
  # measured while other sessions loaded the machine (load average 4.2-5.5 before each run), so a
  # quiet machine is faster (one walker2d run at load 2.8 gave 22.3k). The hybrid column predates
  # ppo VERSION 2 (its PPO phase now runs at the ppo rate); the other columns are unchanged.
  # Base budget B per task (250k, 250k, 200k, 150k) x method_scale: EA rows 6x
  # (it is ~10x cheaper per step, and one generation is up to 128 x horizon
  # steps, so at 1x it would run only 1-2 generations), sb3_ppo 0.25x, sb3_sac
  # 0.015x (one gradient update per step after learning_starts=1000).
  # Seconds per run = steps / rate (SAC: (steps - 1000) x s/update):
  #   double_pend  ea 20  ppo 36  hybrid 74  sb3_ppo 74  sb3_sac 110            = 314
  #   walker2d     ea 76  ea_rnn 82  ppo 28  hybrid 100  sb3_ppo 106  sac 82    = 474
  #   quadruped    ea 55  ppo 28  hybrid 133  sb3_ppo 76  sb3_sac 48            = 340
  #   humanoid     ea 99  ppo 26  hybrid 88  sb3_ppo 44  sb3_sac 42             = 299
  # per seed 1427 s; x 3 seeds = 4281 s (before ppo VERSION 2: 1711 s and 5133 s).
  # Evaluation: 6 points x 5 episodes (3 on the 6000-step double pendulum), <= ~12 s per run x 63 runs <= 750 s; process
  # start-up ~2 s x 63. Total ~6000 s < 7200 s (2 h), ~15% headroom. Runs are
  # measured one at a time on the whole machine, so the sum holds with --jobs 1
  # or 2 alike. Re-measure with `locobench perf` and adjust B or the scales here.
  # The budgets below are 0.6x the B above (150k, 150k, 120k, 90k): ~860 s
  # per seed by the same arithmetic (~1030 s before ppo VERSION 2), ~2600 s for
  # 3 seeds plus evaluation, so
  # `make reproduce` leaves room for the report and a busy machine. The wall
  # time measured for `make reproduce` is in the README.
  # Every thesis method (ea, ea_rnn, ppo, hybrid) gets the same env-step budget on
  # a task, as in the thesis's figures; only the SB3 baselines (not in the
  # thesis) are scaled down, and the report labels every row's budget. Measured
  # run time at these budgets: 2440 s of runs with the EA rows at 6x (20 min with
  # --jobs 2); with the EA at 1x the EA rows take ~60 s instead of ~370 s.
  quick:
    seeds: 3
    budget: {env_steps: 150_000, eval_every: 30_000, eval_episodes: 5}
    task_budgets:
      thesis/double_pendulum: {eval_episodes: 3}
      thesis/quadruped: {env_steps: 120_000, eval_every: 24_000}
      thesis/humanoid: {env_steps: 90_000, eval_every: 18_000}
    # hybrid 12.5x (candidate_budget each): EA 1-4 whole generations (worst case 128 x horizon
    # steps each) then 5 PPO-length candidates: ~5x the PPO row's time, ~+45 min with --jobs 2
    # by the rates above (an estimate; re-measure). Measured on this branch under load (load
    # average 6-8, EA and PPO still soft-budgeted): the quadruped seed-0 cell took 919 s wall, EA 2
    # generations (835k steps), 5 candidates.
    method_scale: {sb3_ppo: 0.25, sb3_sac: 0.015, hybrid: 12.5}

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
