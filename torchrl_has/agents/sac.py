"""Flat SAC baselines (paper Fig. 4: SAC, and SACR = SAC with each action repeated k times).

TorchRL's own pieces: a tanh-Gaussian ``ProbabilisticActor``, a ``ValueOperator`` critic,
``SACLoss`` with TD(0) and ``SoftUpdate``. SACR wraps the env in TorchRL's
``FrameSkipTransform`` (the action repeated k times, rewards summed). Inputs are
standardised with the same :class:`ObservationNorm` as HAS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.envs import FrameSkipTransform
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from torchrl_has import _keys
from torchrl_has.agents.base import AgentDefaultsMixin, Algorithm, OptimizersMixin, adam, optimizer_step, register
from torchrl_has.data.transitions import DEFAULT_EXCLUDE
from torchrl_has.envs import make_env
from torchrl_has.modules import ObservationNorm, make_critic
from torchrl_has.modules._nets import NormalHead
from torchrl_has.objectives.fast import FastSACLoss, ForeachSoftUpdate


@dataclass
class SACConfig:
    """Flat SAC settings (a run takes them from its ``network`` and ``optim`` sections)."""

    hidden: tuple[int, ...] = field(default_factory=lambda: (256, 256))
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    alpha_init: float = 0.1
    # None: TorchRL's -dim(A)
    target_entropy: float | None = None
    # the losses through FastSACLoss and the targets through ForeachSoftUpdate (the same
    # math on plain tensors, tests/test_fast_loss.py); False: TorchRL's SACLoss as it is
    fast_loss: bool = False
    # TorchRL's loss_function of the critics: "smooth_l1" (its default) or "l2"
    critic_loss: str = "smooth_l1"
    # False: the networks read the raw observation (the norm passes it through unchanged)
    observation_norm: bool = True

    def validate(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        for name in ("lr", "alpha_init"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class FlatSACAgent(AgentDefaultsMixin, OptimizersMixin, nn.Module):
    """SAC on the env's actions, with the interface the training loop expects of an agent.

    Example:
        >>> from torchrl.data import Bounded
        >>> agent = FlatSACAgent(SACConfig(hidden=(16,)), obs_dim=4, action_spec=Bounded(-1.0, 1.0, shape=(2,)))
        >>> list(agent.learners())
        ['sac']
    """

    def __init__(self, config: SACConfig, obs_dim: int, action_spec: Bounded):
        super().__init__()
        config.validate()
        self.config = config
        hidden = tuple(config.hidden)
        act_dim = action_spec.shape[-1]
        self.obs_norm = ObservationNorm(obs_dim, enabled=config.observation_norm)
        actor = ProbabilisticActor(
            TensorDictModule(
                NormalHead(obs_dim, act_dim, hidden),
                in_keys=[_keys.OBSERVATION_NORM],
                out_keys=["loc", "scale"],
            ),
            in_keys=["loc", "scale"],
            out_keys=[_keys.ACTION],
            spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
            return_log_prob=True,
        )
        self.loss = SACLoss(
            actor,
            make_critic(obs_dim, act_dim, hidden=hidden),
            action_spec=action_spec,
            alpha_init=config.alpha_init,
            delay_qvalue=True,
            target_entropy="auto" if config.target_entropy is None else float(config.target_entropy),
            loss_function=config.critic_loss,
        )
        self.loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
        _ = self.loss.target_entropy  # registers its buffer now, for load_state_dict
        self.actor = actor
        self.policy = TensorDictSequential(self.obs_norm, actor)
        self._loss_path = FastSACLoss(self.loss) if config.fast_loss else self.loss
        updater = ForeachSoftUpdate if config.fast_loss else SoftUpdate
        self.target_updaters = {"sac": updater(self.loss, tau=config.tau)}
        self.optimizers = {"sac": adam(self.loss.parameters(), config.lr)}

    def observe(self, batch: TensorDictBase) -> None:
        self.obs_norm.update(batch)

    def set_training_step(self, step: int) -> None:
        """Flat SAC has no schedule; kept for the loop's agent interface."""

    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        return {"sac": batch.exclude(*DEFAULT_EXCLUDE).reshape(-1)}

    def learners(self) -> dict[str, str]:
        """Learner name -> the buffer it samples from."""
        return {"sac": "sac"}

    def update(self, name: str, batch: TensorDictBase) -> dict[str, float]:
        self.obs_norm(batch)
        out = self._loss_path(batch)
        optimizer_step(name, self.optimizers[name], out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"])
        self.target_updaters[name].step()
        return {
            "loss_actor": out["loss_actor"].item(),
            "loss_qvalue": out["loss_qvalue"].item(),
            "alpha": out["alpha"].item(),
            # the policy's entropy estimate, -log pi(a|s) on the batch: what alpha is tuned to
            "entropy": out["entropy"].item(),
        }


def _make_env(cfg, *, seed: int, num_envs: int):
    """SACR: the action repeated ``action_repeat`` env steps, rewards summed."""
    env = make_env(cfg.env.task, seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                   reward_scale=cfg.env.reward_scale,
                   max_episode_steps=cfg.env.max_episode_steps)
    if cfg.action_repeat > 1:
        env.append_transform(FrameSkipTransform(cfg.action_repeat))
    return env


def _make_agent(cfg, env) -> FlatSACAgent:
    optim = cfg.optim
    sac = SACConfig(hidden=tuple(cfg.network.hidden), gamma=optim.gamma_low, tau=optim.tau, lr=optim.lr,
                    alpha_init=optim.alpha_init, target_entropy=optim.target_entropy,
                    fast_loss=optim.fast_sac, observation_norm=cfg.network.observation_norm,
                    critic_loss=optim.critic_loss)
    return FlatSACAgent(sac, env.observation_spec[_keys.OBSERVATION].shape[-1], env.full_action_spec[_keys.ACTION])


def _validate(cfg) -> None:
    """Flat SAC takes every setting the others refuse (the entropy target, the repeat)."""


register(Algorithm("sac", make_env=_make_env, make_agent=_make_agent, validate=_validate))
