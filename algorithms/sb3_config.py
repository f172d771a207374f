"""Config models of the Stable-Baselines3 baselines: RL Zoo's MuJoCo hyper-parameters.

rl-baselines3-zoo ``hyperparams/{ppo,sac,td3}.yml``, the generic MuJoCo entries. Keys other than
``policy``, ``n_envs``, ``subprocess_envs``, ``net_arch``, ``normalize`` and ``action_noise_std`` are passed
to the SB3 constructor as they are.
"""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from algorithms.config import Bool, Float, Int, MethodConfig

_Pos = Annotated[Int, Field(ge=1)]
#: SB3's ``gradient_steps=-1``: as many gradient steps as env steps were collected.
GRADIENT_STEPS_AS_COLLECTED = -1


class SB3Config(MethodConfig):
    """Keys every SB3 baseline has."""

    policy: Literal["ffnn"] = Field("ffnn", description="network kind; SB3 baselines support 'ffnn' only "
                                    "(MlpPolicy)")
    n_envs: Int = Field(1, ge=1, description="parallel training envs")
    subprocess_envs: Bool | None = Field(None, description="run envs in subprocesses (null = when n_envs > 1 and "
                                         "> 1 core)")


class SB3PPOConfig(SB3Config):
    """SB3 PPO: n_steps 2048, batch 64, 10 epochs, gae 0.95, gamma 0.99, lr 3e-4, clip 0.2, VecNormalize."""

    method_name = "sb3_ppo"

    net_arch: list[_Pos] = Field([64, 64], description="hidden layer sizes of the actor and critic MLPs")
    normalize: Bool = Field(True, description="VecNormalize observations and rewards (RL Zoo MuJoCo); the policy "
                            "carries the obs stats")
    learning_rate: Float = Field(3e-4, ge=0, description="Adam learning rate")
    gamma: Float = Field(0.99, ge=0, le=1, description="discount")
    batch_size: Int = Field(64, ge=1, description="minibatch size")
    n_steps: Int = Field(2048, ge=1, description="steps per env per rollout")
    n_epochs: Int = Field(10, ge=1, description="passes over each rollout")
    gae_lambda: Float = Field(0.95, ge=0, le=1, description="GAE lambda")
    clip_range: Float = Field(0.2, gt=0, description="clip epsilon")
    ent_coef: Float = Field(0.0, ge=0, description="entropy coefficient")
    vf_coef: Float = Field(0.5, ge=0, description="value loss weight")
    max_grad_norm: Float = Field(0.5, gt=0, description="gradient norm clip")


class _OffPolicy(SB3Config):
    """Keys SAC and TD3 share (replay buffer, soft target updates)."""

    learning_rate: Float = Field(3e-4, ge=0, description="Adam learning rate")
    gamma: Float = Field(0.99, ge=0, le=1, description="discount")
    batch_size: Int = Field(256, ge=1, description="minibatch size")
    learning_starts: Int = Field(10_000, ge=0, description="random steps before learning (capped at 10% of the "
                                 "budget)")
    buffer_size: Int = Field(1_000_000, ge=1, description="replay buffer size")
    tau: Float = Field(0.005, gt=0, le=1, description="target network soft-update rate")
    train_freq: Int = Field(1, ge=1, description="env steps between updates")
    gradient_steps: Int = Field(1, ge=GRADIENT_STEPS_AS_COLLECTED, description="gradient steps per update (-1: as "
                                "many as env steps collected)")


class SB3SACConfig(_OffPolicy):
    """SB3 SAC: learning_starts 10000, batch 256, buffer 1e6, auto entropy."""

    method_name = "sb3_sac"

    net_arch: list[_Pos] = Field([256, 256], description="hidden layer sizes of the actor and critic MLPs")
    ent_coef: Literal["auto"] | Annotated[Float, Field(ge=0)] = Field("auto", description="entropy coefficient "
                                                                      "('auto' = learned temperature)")


class SB3TD3Config(_OffPolicy):
    """SB3 TD3: learning_starts 10000, Gaussian action noise 0.1, net [400, 300], lr 1e-3, batch 256."""

    method_name = "sb3_td3"

    net_arch: list[_Pos] = Field([400, 300], description="hidden layer sizes of the actor and critic MLPs")
    learning_rate: Float = Field(1e-3, ge=0, description="Adam learning rate")
    action_noise_std: Float = Field(0.1, ge=0, description="std of the Gaussian exploration noise (action units)")
    policy_delay: Int = Field(2, ge=1, description="critic updates per actor update")


MODELS = {"ppo": SB3PPOConfig, "sac": SB3SACConfig, "td3": SB3TD3Config}
