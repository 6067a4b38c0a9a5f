"""MOC, the multi-updates option-critic baseline, as an agent for the training loop.

MOC (Klissarov & Precup, "Flexible Option Learning", NeurIPS 2021) is option-critic in
which every option learns from every transition, weighted by the probability that it
could have produced it (:func:`~torchrl_has.objectives.moc.option_update_weights`). Its
continuous-control learner is the authors' PPO option-critic
(``mklissa/MOC``, ``continuous_control/baselines/ppoc_int``, run with ``--multi``): a
rollout of ``horizon`` env steps, GAE over the option values, then for each option in turn
``epochs`` passes of minibatch PPO steps on the whole rollout, weighted for that option,
and one full-batch step each of the terminations and of the policy over options.

The acting policy (one ``TensorDictSequential``, every step a decision):

    observation norm -> pi_Omega's draw -> termination of o- with beta(s, o-) (HASTermination
    "learned"; always at an episode's first step) -> pi(a|s, o)

in an env with :class:`~torchrl_has.transforms.OptionScheduler` (``k=1``, ``discrete=True``)
carrying the option into the next step's ``"prev_option"``. The agent keeps the collected
steps until a horizon is full (:meth:`MOCAgent.learn_on_policy`); that rollout is its
builder state, so a resumed run continues the same PPO batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import Bounded

from torchrl_has import _keys
from torchrl_has.agents.base import (
    Algorithm,
    OnPolicyStorageMixin,
    OptimizersMixin,
    check_only_sac_settings,
    optimizer_step,
    register,
    scaled_box,
)
from torchrl_has.envs import make_env
from torchrl_has.modules import ObservationNorm, TerminationNetwork, make_discrete_critic, make_option_policy
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.moc import (
    IntraOptionGaussians,
    all_action_log_probs,
    all_option_probs,
    all_terminations,
    make_moc_actor,
    make_moc_policy,
    make_option_value,
)
from torchrl_has.objectives.moc import (
    MOCPPOLoss,
    MOCTerminationLoss,
    OptionPolicyLoss,
    importance_log_ratios,
    moc_advantages,
    option_transition_probs,
    option_update_weights,
    sample_eta,
)
from torchrl_has.settings import ConfigError, check_range, check_types
from torchrl_has.transforms import OptionScheduler


@dataclass
class MOCConfig:
    """MOC's settings; defaults are the authors' continuous-control ones (``run_mujoco.py``
    and ``pposgd_simple.py`` of ``mklissa/MOC``, with the README's launch line
    ``--nointfc --eta 0.9 --mainlr 8e-5 --intlr 8e-5 --piolr 8e-5``). The networks' sizes
    are HAS's (the agent's ``hidden``), not the authors' 2 x 64.

    Attributes:
        num_options: N (``run_mujoco.py --opt``, default 2).
        horizon: env steps per PPO batch (``timesteps_per_batch=2048``). A collected batch is
            never split: the update runs on all the steps stored once ``horizon`` is reached.
        epochs: passes over the batch per option (``optim_epochs=10``).
        minibatch_size: steps per PPO step (``optim_batchsize=64`` with ``--multi``); the
            last partial minibatch of a pass is dropped, as baselines' ``Dataset.iterate_once``.
        clip_epsilon: PPO's clip (``clip_param=0.2``, constant schedule).
        entropy_coeff: the intra-option policies' entropy bonus (``entcoeff=0.0``).
        critic_coeff: weight of the value loss in the PPO loss (1: ``total_loss = pol_surr +
            pol_entpen + vf_loss``).
        option_entropy_coeff: pi_Omega's entropy bonus (the 0.01 of ``op_loss``, on the
            entropy averaged over options).
        gamma, gae_lambda: GAE's discount and lambda (0.99, 0.95).
        lr: Adam rate of the intra-option policies and critics (``--mainlr``: README 8e-5;
            ``run_mujoco.py`` default 1e-4).
        termination_lr: of the terminations (``--piolr``, 8e-5).
        option_policy_lr: of pi_Omega (``--intlr``, 8e-5).
        adam_eps: Adam's epsilon (``adam_epsilon=1e-5``).
        eta: share of the other options' update (``--eta``: README 0.9; the flag's default 0.1).
        normalize_advantage: standardise the intra-option advantage over the batch (the
            authors' ``atarg``).
        log_std_init: the initial log-std of every option's Gaussian (the authors' 0).
    """

    num_options: int = 2
    horizon: int = 2048
    epochs: int = 10
    minibatch_size: int = 64
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.0
    critic_coeff: float = 1.0
    option_entropy_coeff: float = 0.01
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 8e-5
    termination_lr: float = 8e-5
    option_policy_lr: float = 8e-5
    adam_eps: float = 1e-5
    eta: float = 0.9
    normalize_advantage: bool = True
    log_std_init: float = 0.0

    def validate(self) -> None:
        """Raises a :class:`~torchrl_has.settings.ConfigError` naming the first setting whose
        type or range is wrong."""
        check_types(self)
        # one option leaves nothing to choose: the policy over options and the terminations need >= 2
        check_positive_int("num_options", self.num_options, minimum=2)
        for name in ("horizon", "epochs", "minibatch_size"):
            check_positive_int(name, getattr(self, name))
        if self.minibatch_size > self.horizon:
            raise ConfigError("minibatch_size", self.minibatch_size, f"<= horizon ({self.horizon})",
                              related=("horizon",))
        check_range("clip_epsilon", self.clip_epsilon, 0, 1, low_open=True, high_open=True)
        for name in ("entropy_coeff", "option_entropy_coeff"):
            check_range(name, getattr(self, name), 0)
        for name in ("critic_coeff", "lr", "termination_lr", "option_policy_lr", "adam_eps"):
            check_range(name, getattr(self, name), 0, low_open=True)
        check_range("gamma", self.gamma, 0, 1, low_open=True)
        for name in ("gae_lambda", "eta"):
            check_range(name, getattr(self, name), 0, 1)


# what the rollout storage keeps of each collected step
ROLLOUT_KEYS = [_keys.OBSERVATION, _keys.ACTION, _keys.OPTION, _keys.PREV_OPTION, _keys.IS_INIT,
                ("next", _keys.OBSERVATION), ("next", _keys.REWARD), ("next", _keys.DONE),
                ("next", _keys.TERMINATED)]


class MOCAgent(OnPolicyStorageMixin, OptimizersMixin, nn.Module):
    """MOC for one env (batched envs included), learning on-policy.

    Args:
        config: the method's settings.
        obs_dim: size of ``"observation"``; state_dim: of ``"state"`` (unused: MOC reads the
            observation; kept for the agents' common constructor).
        action_spec: the env's action box.
        hidden: every network's hidden sizes (shared with HAS).

    Example:
        >>> from torchrl.data import Bounded
        >>> agent = MOCAgent(MOCConfig(horizon=8, minibatch_size=4), obs_dim=4, state_dim=2,
        ...                  action_spec=Bounded(-1.0, 1.0, shape=(2,)), hidden=(16,))
        >>> agent.learners(), sorted(agent.optimizers)
        ({}, ['moc', 'option_policy', 'termination'])
    """

    def __init__(self, config: MOCConfig, *, obs_dim: int, state_dim: int, action_spec: Bounded,
                 hidden=(256, 256)) -> None:
        super().__init__()
        config.validate()
        self.config = config
        hidden = tuple(hidden)
        n = config.num_options
        box = scaled_box(action_spec, 1.0)
        self.obs_norm = ObservationNorm(obs_dim)
        self.gaussians = IntraOptionGaussians(obs_dim, box.shape[-1], n, hidden, log_std_init=config.log_std_init)
        self.actor = make_moc_actor(self.gaussians, box)
        self.q_critic = make_discrete_critic(obs_dim, n, hidden=hidden)  # Q(s, .)
        self.option_policy = make_option_policy(obs_dim, n, discrete=True, hidden=hidden)  # pi_Omega
        self.termination_network = TerminationNetwork(obs_dim, n, hidden)  # beta(s, o)
        self.policy = make_moc_policy(self.obs_norm, self.option_policy, self.termination_network, self.actor)

        self.ppo_loss = MOCPPOLoss(self.actor, make_option_value(self.q_critic.module), num_options=n,
                                   clip_epsilon=config.clip_epsilon, critic_coeff=config.critic_coeff,
                                   entropy_coeff=config.entropy_coeff)
        self.termination_loss = MOCTerminationLoss(self.termination_network, n)
        self.option_policy_loss = OptionPolicyLoss(self.option_policy, entropy_coeff=config.option_entropy_coeff)

        def adam(params, lr):
            return torch.optim.Adam(list(params), lr=lr, eps=config.adam_eps)

        self.optimizers = {
            "moc": adam([*self.gaussians.parameters(), *self.q_critic.parameters()], config.lr),
            "termination": adam(self.termination_network.parameters(), config.termination_lr),
            "option_policy": adam(self.option_policy.parameters(), config.option_policy_lr),
        }
        self.register_buffer("_step", torch.zeros((), dtype=torch.long))
        self._rollout: TensorDictBase | None = None

    LEARNER = "moc"
    ROLLOUT_KEYS = ROLLOUT_KEYS

    # --- the training loop's agent interface ------------------------------------------------
    def observe(self, batch: TensorDictBase) -> None:
        """Input statistics (the authors' ``ob_rms``, updated here per collected batch)."""
        self.obs_norm.update(batch)

    def set_training_step(self, step: int) -> None:
        self._step.fill_(int(step))

    # --- the learner ----------------------------------------------------------------------------
    @torch.no_grad()
    def prepare(self, rollout: TensorDictBase) -> tuple[TensorDictBase, float]:
        """The PPO batch of a rollout ([envs, T], time last), flattened, and the eta drawn.

        Every quantity comes from the networks as they are before the batch's updates (the
        old policy): advantages and targets, each option's weight w_t(o) and w_{t-1}(o),
        the log-ratios rho_t(o) and log pi_old(a_t|s_t, o).
        """
        cfg, n = self.config, self.config.num_options
        td = self.obs_norm(rollout.clone(False))
        obs, next_obs = td.get(_keys.OBSERVATION_NORM), td.get(("next", _keys.OBSERVATION_NORM))
        option, prev = td.get(_keys.OPTION).float(), td.get(_keys.PREV_OPTION).float()
        is_init = td.get(_keys.IS_INIT).bool()
        q, next_q = self.q_critic.module(obs), self.q_critic.module(next_obs)
        betas = all_terminations(self.termination_network, obs, n)
        next_betas = all_terminations(self.termination_network, next_obs, n)
        probs = all_option_probs(self.option_policy, obs)
        next_probs = all_option_probs(self.option_policy, next_obs)
        log_probs = all_action_log_probs(self.actor, obs, td.get(_keys.ACTION), n)

        # the trajectory goes on to the next row unless the episode ends, the rollout ends,
        # or the collector's trajectory id changes
        cut = td.get(("next", _keys.DONE)).bool().clone()
        cut[:, -1] = True
        if _keys.TRAJ_IDS in td.keys(True):
            ids = td.get(_keys.TRAJ_IDS)
            cut[:, :-1] |= (ids[:, 1:] != ids[:, :-1]).reshape(cut[:, :-1].shape)
        next_option = torch.cat([option[:, 1:], option[:, -1:]], dim=1)  # read where not cut
        out = moc_advantages(
            gamma=cfg.gamma, lmbda=cfg.gae_lambda, q=q, betas=betas, option_probs=probs, next_q=next_q,
            next_betas=next_betas, next_option_probs=next_probs, option=option, prev_option=prev,
            next_option=next_option, is_init=is_init, reward=td.get(("next", _keys.REWARD)), cut=cut,
            terminated=td.get(("next", _keys.TERMINATED)),
        )
        beta_prev = torch.where(is_init, 1.0, (betas * prev).sum(-1, keepdim=True))
        eta = sample_eta(cfg.eta)
        weight = option_update_weights(beta_prev, probs, prev, option, is_init, eta)
        # w_{t-1}: the previous row's weights within a trajectory; the executed o_{t-1}
        # where that row is not stored (the rollout's first step); 0 at an episode's start
        follows = torch.cat([torch.zeros_like(cut[:, :1]), ~cut[:, :-1]], dim=1)
        prev_weight = torch.where(follows, torch.cat([prev[:, :1], weight[:, :-1]], dim=1), prev)
        prev_weight = torch.where(is_init, 0.0, prev_weight)
        log_ratio = importance_log_ratios(log_probs, option, option_transition_probs(next_betas, next_probs, next_option),
                                          ~cut)
        advantage = out["advantage"]
        if cfg.normalize_advantage:
            advantage = (advantage - advantage.mean()) / advantage.std(unbiased=False).clamp_min(1e-8)
        batch = TensorDict({
            _keys.OBSERVATION_NORM: obs,
            _keys.ACTION: td.get(_keys.ACTION),
            _keys.OPTION: option,
            _keys.BETA: beta_prev,
            _keys.ADVANTAGE: advantage,
            _keys.VALUE_TARGET: out["value_target"],
            _keys.OPTION_ADVANTAGE: out["option_advantage"],
            _keys.TERMINATION_ADVANTAGE: out["termination_advantage"],
            _keys.OPTION_WEIGHT: weight,
            _keys.PREV_OPTION_WEIGHT: prev_weight,
            _keys.OPTION_LOG_RATIO: log_ratio,
            _keys.OPTION_ACTION_LOG_PROB: log_probs,
        }, batch_size=rollout.batch_size)
        return batch.reshape(-1), eta

    def learn(self, rollout: TensorDictBase) -> tuple[int, dict[str, float]]:
        """One PPO batch: per option, ``epochs`` passes of minibatch steps of the weighted PPO
        loss; then one full-batch step of the terminations and one of pi_Omega.

        Returns:
            (optimiser steps run, mean metrics).
        """
        cfg, n = self.config, self.config.num_options
        batch, eta = self.prepare(rollout)
        size = batch.numel()
        mb = min(cfg.minibatch_size, size)
        totals: dict[str, float] = {}
        steps = 0
        diagnostics: dict[str, float] = {}
        for option in range(n):
            # the ratios before this option's steps and after them
            before = self.ppo_loss.ratio_diagnostics(batch, option)
            for _ in range(cfg.epochs):
                perm = torch.randperm(size)
                for i in range(size // mb):
                    out = self.ppo_loss(batch[perm[i * mb:(i + 1) * mb]], option)
                    loss = out["loss_objective"] + out["loss_critic"]
                    if "loss_entropy" in out.keys():
                        loss = loss + out["loss_entropy"]
                    optimizer_step("moc", self.optimizers["moc"], loss)
                    steps += 1
                    for key in ("loss_objective", "loss_critic", "clip_fraction"):
                        totals[key] = totals.get(key, 0.0) + out[key].item()
            after = self.ppo_loss.ratio_diagnostics(batch, option)
            diagnostics.update({f"option{option}/weight": before["weight"],
                                f"option{option}/correction_abs": before["correction_abs"],
                                f"option{option}/clip_fraction_at_start": before["clip_fraction"],
                                f"option{option}/clip_fraction_weighted_at_start": before["clip_fraction_weighted"],
                                # 0 for the first option; for the next ones, how far the shared
                                # trunk's steps for the earlier options moved this option's policy
                                f"option{option}/policy_clip_fraction_weighted_at_start":
                                    before["policy_clip_fraction_weighted"]})
            diagnostics.update({f"option{option}/{key}_at_end": after[key] for key in
                                ("clip_fraction", "clip_fraction_weighted", "policy_clip_fraction_weighted",
                                 "log_ratio_abs")})
        metrics = {key: value / max(steps, 1) for key, value in totals.items()}
        metrics.update(diagnostics)
        term = self.termination_loss(batch)
        optimizer_step("termination", self.optimizers["termination"], term["loss_termination"])
        pi = self.option_policy_loss(batch)
        optimizer_step("option_policy", self.optimizers["option_policy"], pi["loss_option_policy"])
        option = batch.get(_keys.OPTION)
        metrics.update({
            "loss_termination": term["loss_termination"].item(),
            "loss_option_policy": pi["loss_option_policy"].item(),
            "beta": term["beta"].item(),
            "option_entropy": pi["option_entropy"].item(),
            "eta": eta,
            # the mean update weight of the options that did not act: MOC's extra updates
            "weight_other": (batch.get(_keys.OPTION_WEIGHT) * (1 - option)).sum(-1).mean().item()
            / max(n - 1, 1),
            "value_target": batch.get(_keys.VALUE_TARGET).mean().item(),
            "batch_steps": float(size),
        })
        return steps + 2, metrics


def _make_env(cfg, *, seed: int, num_envs: int):
    """Option-critic: a decision (termination, then maybe a new option) at every step."""
    env = make_env(cfg.env.task, seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                   max_episode_steps=cfg.env.max_episode_steps)
    env.append_transform(OptionScheduler(cfg.moc.num_options, k=1, discrete=True))
    return env


def _make_agent(cfg, env) -> MOCAgent:
    spec = env.observation_spec
    return MOCAgent(cfg.moc, obs_dim=spec[_keys.OBSERVATION].shape[-1], state_dim=spec[_keys.STATE].shape[-1],
                    action_spec=env.full_action_spec[_keys.ACTION], hidden=cfg.network.hidden)


def _validate(cfg) -> None:
    check_only_sac_settings(cfg)
    if cfg.her.enabled:
        raise ConfigError("her.enabled", True, "false with algorithm='moc' (an on-policy learner "
                          "has no replay buffer to relabel)", related=("algorithm",))


register(Algorithm("moc", make_env=_make_env, make_agent=_make_agent, validate=_validate, sections={"moc": MOCConfig}))
