"""Flat PPO, the control of MOC: MOC's PPO learner with one policy and no options.

MOC learns with the authors' PPO (:mod:`~torchrl_has.agents.moc`). Whether a MOC run that
does not learn a task is short of PPO's sample budget or held back by the option machinery
is read from this control: the same settings (``moc.horizon``, ``epochs``,
``minibatch_size``, ``clip_epsilon``, ``gamma``, ``gae_lambda``, ``lr``, ``adam_eps``,
``entropy_coeff``, ``critic_coeff``, ``normalize_advantage``, ``log_std_init``), the same
networks as one MOC option (a tanh-squashed Gaussian with a state-independent log-std, and a
value MLP), through the same on-policy hook of the training loop, with TorchRL's own
``ClipPPOLoss`` and ``GAE`` and nothing of MOC's.

One PPO batch: ``horizon`` env steps; GAE(gamma, lambda) with the value network as it is
before the batch's updates; the advantages standardised over the batch (as MOC does); then
``epochs`` passes of shuffled minibatches of the clipped surrogate plus the value loss.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_has import _keys
from torchrl_has.agents.base import (
    Algorithm,
    OnPolicyStorageMixin,
    OptimizersMixin,
    check_only_sac_settings,
    optimizer_step,
    register,
)
from torchrl_has.agents.moc import MOCConfig
from torchrl_has.envs import make_env
from torchrl_has.modules import ObservationNorm
from torchrl_has.modules._nets import mlp
from torchrl_has.settings import ConfigError

# what the rollout storage keeps of each collected step
ROLLOUT_KEYS = [_keys.OBSERVATION, _keys.ACTION, ("next", _keys.OBSERVATION),
                ("next", _keys.REWARD), ("next", _keys.DONE), ("next", _keys.TERMINATED)]
LOG_PROB = "action_log_prob"


class _Gaussian(nn.Module):
    """loc from an MLP of the observation, a learned state-independent log-std (one MOC option)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden, log_std_init: float) -> None:
        super().__init__()
        self.net = mlp(obs_dim, action_dim, hidden)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.net(observation)
        return loc, self.log_std.exp().expand_as(loc)


class PPOAgent(OnPolicyStorageMixin, OptimizersMixin, nn.Module):
    """Flat PPO for one env (batched envs included), learning on-policy.

    Args:
        config: MOC's settings (the option-specific ones are not read).
        obs_dim: size of ``"observation"``.
        action_spec: the env's action box.
        hidden: the networks' hidden sizes.

    Example:
        >>> from torchrl.data import Bounded
        >>> agent = PPOAgent(MOCConfig(horizon=8, minibatch_size=4), obs_dim=4,
        ...                  action_spec=Bounded(-1.0, 1.0, shape=(2,)), hidden=(16,))
        >>> agent.learners(), sorted(agent.optimizers)
        ({}, ['ppo'])
    """

    def __init__(self, config: MOCConfig, *, obs_dim: int, action_spec: Bounded, hidden=(256, 256)) -> None:
        super().__init__()
        config.validate()
        self.config = config
        hidden = tuple(hidden)
        self.obs_norm = ObservationNorm(obs_dim)
        self.gaussian = _Gaussian(obs_dim, action_spec.shape[-1], hidden, config.log_std_init)
        self.actor = ProbabilisticActor(
            TensorDictModule(self.gaussian, in_keys=[_keys.OBSERVATION_NORM], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"], out_keys=[_keys.ACTION], spec=action_spec, distribution_class=TanhNormal,
            distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
            return_log_prob=True, log_prob_key=LOG_PROB,
        )
        self.value = ValueOperator(mlp(obs_dim, 1, hidden), in_keys=[_keys.OBSERVATION_NORM])
        self.policy = TensorDictSequential(self.obs_norm, self.actor)
        self.loss = ClipPPOLoss(
            self.actor, self.value, clip_epsilon=config.clip_epsilon, entropy_bonus=config.entropy_coeff > 0,
            entropy_coeff=config.entropy_coeff if config.entropy_coeff > 0 else None,
            critic_coeff=config.critic_coeff, loss_critic_type="l2", normalize_advantage=False,
        )
        self.loss.set_keys(sample_log_prob=LOG_PROB)
        self.gae = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=self.value)
        self.optimizers = {"ppo": torch.optim.Adam([*self.gaussian.parameters(), *self.value.parameters()],
                                                   lr=config.lr, eps=config.adam_eps)}
        self._rollout: TensorDictBase | None = None

    LEARNER = "ppo"
    ROLLOUT_KEYS = ROLLOUT_KEYS

    # --- the training loop's agent interface ------------------------------------------------
    def observe(self, batch: TensorDictBase) -> None:
        """Input statistics, updated per collected batch (as MOC's)."""
        self.obs_norm.update(batch)

    def set_training_step(self, step: int) -> None:
        pass

    # --- the learner ----------------------------------------------------------------------------
    @torch.no_grad()
    def prepare(self, rollout: TensorDictBase) -> TensorDictBase:
        """The flat PPO batch of a rollout ([envs, T], time last): TorchRL's GAE and the
        behaviour log-probabilities, from the networks before the batch's updates."""
        td = self.obs_norm(rollout.clone(False))
        # the last stored step of each row is cut: GAE bootstraps it from V(s')
        done = td.get(("next", _keys.DONE)).clone()
        done[:, -1] = True
        td.set(("next", _keys.DONE), done)
        td = self.gae(td)
        dist = self.actor.get_dist(td)
        td.set(LOG_PROB, dist.log_prob(td.get(_keys.ACTION)))
        if self.config.normalize_advantage:
            adv = td.get("advantage")
            td.set("advantage", (adv - adv.mean()) / adv.std(unbiased=False).clamp_min(1e-8))
        return td.reshape(-1)

    def learn(self, rollout: TensorDictBase) -> tuple[int, dict[str, float]]:
        """One PPO batch: ``epochs`` passes of shuffled minibatch steps.

        Returns:
            (optimiser steps run, mean metrics).
        """
        cfg = self.config
        batch = self.prepare(rollout)
        size = batch.numel()
        mb = min(cfg.minibatch_size, size)
        totals: dict[str, float] = {}
        steps = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(size)
            for i in range(size // mb):
                out = self.loss(batch[perm[i * mb:(i + 1) * mb]])
                loss = out["loss_objective"] + out["loss_critic"]
                if "loss_entropy" in out.keys():
                    loss = loss + out["loss_entropy"]
                optimizer_step("ppo", self.optimizers["ppo"], loss)
                steps += 1
                for key in ("loss_objective", "loss_critic", "clip_fraction", "kl_approx"):
                    totals[key] = totals.get(key, 0.0) + out[key].item()
        metrics = {key: value / max(steps, 1) for key, value in totals.items()}
        metrics.update({"value_target": batch.get("value_target").mean().item(), "batch_steps": float(size),
                        "log_std": self.gaussian.log_std.mean().item()})
        return steps, metrics


def _make_env(cfg, *, seed: int, num_envs: int):
    return make_env(cfg.env.task, seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                    max_episode_steps=cfg.env.max_episode_steps)


def _make_agent(cfg, env) -> PPOAgent:
    return PPOAgent(cfg.moc, obs_dim=env.observation_spec[_keys.OBSERVATION].shape[-1],
                    action_spec=env.full_action_spec[_keys.ACTION], hidden=cfg.network.hidden)


def _validate(cfg) -> None:
    check_only_sac_settings(cfg)
    if cfg.her.enabled:
        raise ConfigError("her.enabled", True, "false with algorithm='ppo' (an on-policy learner "
                          "has no replay buffer to relabel)", related=("algorithm",))


# MOC's own settings section: the control reads MOC's PPO settings
register(Algorithm("ppo", make_env=_make_env, make_agent=_make_agent, validate=_validate, sections={"moc": MOCConfig}))
