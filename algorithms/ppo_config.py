"""The PPO method's config model (appendix B defaults for thesis tasks, documented choices elsewhere)."""
from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, ValidationInfo, model_validator

from algorithms.config import Bool, Float, Int, MethodConfig, per_task

SIGMA_MODES = ("decay", "param", "network")
ADVANTAGES = ("mc", "gae")
DTYPES = ("float32", "float64")
BACKWARDS = ("auto", "autograd", "manual")
#: Reference tasks (no appendix B numbers): the common PPO rate for 64x64 nets (RL Zoo / SB3).
REFERENCE_LR = 3e-4
#: Reference tasks: a batch ends after this many steps (32 x 1000-step episodes would be 32k).
REFERENCE_MAX_STEPS_PER_BATCH = 4096
#: Reference tasks: the hidden layers of the policy and value nets.
REFERENCE_HIDDEN = (64, 64)

_Pos = Annotated[Int, Field(ge=1)]
_Beta = Annotated[Float, Field(ge=0, lt=1)]


class PPOConfig(MethodConfig):
    """PPO (algorithm 2, appendix B)."""

    method_name = "ppo"

    policy: Literal["ffnn", "rnn"] = Field("ffnn", description="policy network: 'ffnn' or 'rnn' (an Elman layer of "
                                           "rnn_units after the input)")
    rnn_units: Int = Field(16, ge=1, description="Elman recurrent units for policy 'rnn' (figure 6.2: 16)")
    layers: list[_Pos] = per_task("appendix B layers; (obs, 64, 64, act) on reference tasks", min_length=2,
                                  description="policy layer sizes (inputs, hidden..., outputs); must start with the "
                                              "task's obs_dim and end with its act_dim")
    lr: Float = per_task("appendix B: 1e-4 pendulum, 5e-5 other thesis tasks; 3e-4 reference tasks", REFERENCE_LR,
                         ge=0, description="Adam learning rate of policy and value net (0: the nets stay as "
                                           "initialised)")
    value_lr: Float | None = Field(None, ge=0, description="Adam learning rate of the value net; null = lr")
    adam_eps: Float = Field(1e-6, gt=0, description="Adam epsilon (appendix B: 1e-6)")
    adam_betas: tuple[_Beta, _Beta] = Field([0.9, 0.999], description="Adam (beta1, beta2) (appendix B: 0.9, 0.999)")
    max_iterations: Int | None = per_task("appendix B PPO_max_iterations: 5000 pendulum, 15000 walker2d, 12000 "
                                          "quadruped, 40000 humanoid; null on reference tasks", None, ge=1,
                                          description="PPO iterations at most, and the span of the sigma decay "
                                                      "(null = until the budget)")
    traj_per_batch: Int = per_task("appendix B: 16 pendulum, 32 others", 32, ge=1,
                                   description="trajectories per batch")
    max_steps_per_batch: Int | None = per_task("null on thesis tasks, 4096 on reference tasks", None, ge=1,
                                               description="also end a batch after this many env steps, cutting its "
                                                           "episodes (null = no limit)")
    minibatch: Int = Field(64, ge=1, description="samples per minibatch (appendix B: 64)")
    epochs: Int = Field(1, ge=1, description="passes over each batch (appendix B: 1)")
    clip: Float = Field(0.2, gt=0, description="PPO clip epsilon (section 3.2.2; appendix B: 0.2)")
    gamma: Float = Field(0.995, ge=0, le=1, description="reward discount (appendix B: 0.995)")
    advantage: Literal[ADVANTAGES] = Field("mc", description="advantage estimator: 'mc' (return-to-go minus V, "
                                           "section 2.3.3) or 'gae'")
    gae_lambda: Float = Field(0.95, ge=0, le=1, description="GAE lambda (advantage 'gae' only)")
    normalize_advantages: Bool = Field(True, description="normalise advantages to zero mean, unit variance per "
                                       "batch (section 2.3.3)")
    sigma_mode: Literal[SIGMA_MODES] = Field("decay", description="exploration sigma (section 2.3.4): 'decay', "
                                             "'param' (learned, outside the net) or 'network'")
    sigma_start: Float = Field(0.5, gt=0, description="sigma at the start (decay schedule start; initial sigma for "
                               "'param' and 'network'; 'network': must lie in (sigma_min, sigma_max))")
    sigma_end: Float = Field(0.2, gt=0, description="sigma at the last iteration (decay mode)")
    sigma_min: Float = Field(0.05, gt=0, description="lowest sigma the 'network' mode can output (< sigma_max)")
    sigma_max: Float = Field(1.0, gt=0, description="highest sigma the 'network' mode can output")
    ent_coef: Float = Field(0.0, ge=0, description="entropy bonus weight in the policy loss (thesis: 0)")
    max_grad_norm: Float | None = Field(None, gt=0, description="clip each net's gradient norm to this (null = no "
                                        "clipping, the thesis)")
    bptt_len: Int = Field(16, ge=1, description="RNN only: truncated-BPTT chunk length in steps")
    n_envs: Int | None = Field(None, ge=1, description="rollout envs; null = traj_per_batch (one env per "
                               "trajectory; never the host's core count). Thesis tasks: the numbers do not "
                               "depend on it")
    workers: Int | None = Field(None, ge=1, description="thesis tasks: processes stepping the vector env (null = "
                                "its default); the numbers do not depend on it")
    subprocess_envs: Bool = Field(False, description="reference tasks: run the envs in subprocesses (the numbers "
                                  "do not depend on it)")
    dtype: Literal[DTYPES] = Field("float32", description="torch dtype of the nets and numpy dtype of rollout "
                                   "inference: 'float32' (fast) or 'float64' (bit-matches the EA's float64 policy)")
    backward: Literal[BACKWARDS] = Field("auto", description="learner gradients: 'auto' (the hand-written FFNN "
                                         "gradients where a start-up self-check proves them bit-identical to "
                                         "autograd on this torch build, else autograd), 'autograd' (the reference) "
                                         "or 'manual' (the fast path without the check)")

    @classmethod
    def task_defaults(cls, task: Any) -> dict:
        """Appendix B numbers on thesis tasks (they have layers); the reference-task choices elsewhere."""
        from algorithms.ppo import APPENDIX_B, MAX_ITERATIONS

        name = str(getattr(task, "name", ""))
        thesis = getattr(task, "layers", None) is not None
        layers = list(task.layers) if thesis else [int(task.obs_dim), *REFERENCE_HIDDEN, int(task.act_dim)]
        return {"layers": layers,
                "lr": 1e-4 if "double_pendulum" in name else (5e-5 if thesis else REFERENCE_LR),
                "max_iterations": MAX_ITERATIONS.get(name),
                "traj_per_batch": APPENDIX_B[name][1] if name in APPENDIX_B else 32,
                "max_steps_per_batch": None if thesis else REFERENCE_MAX_STEPS_PER_BATCH}

    @model_validator(mode="after")
    def _sigma_range(self) -> PPOConfig:
        if not self.sigma_min < self.sigma_max:
            raise ValueError(f"config 'sigma_min'={self.sigma_min} must be < 'sigma_max'={self.sigma_max}")
        if self.sigma_mode == "network" and not self.sigma_min < self.sigma_start < self.sigma_max:
            raise ValueError(f"config 'sigma_start'={self.sigma_start} must lie in (sigma_min, sigma_max) "
                             "for sigma_mode 'network'")
        return self

    @model_validator(mode="after")
    def _layers_fit_the_task(self, info: ValidationInfo) -> PPOConfig:
        task = (info.context or {}).get("task")
        if task is not None and (self.layers[0] != int(task.obs_dim) or self.layers[-1] != int(task.act_dim)):
            raise ValueError(f"config 'layers'={self.layers!r} must start with obs_dim={task.obs_dim} "
                             f"and end with act_dim={task.act_dim}")
        return self
