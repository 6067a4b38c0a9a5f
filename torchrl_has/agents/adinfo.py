"""adInfoHRL, the advantage-weighted information-maximisation baseline, as an agent.

Osa, Tangkaratt & Sugiyama, "Hierarchical Reinforcement Learning via Advantage-Weighted
Information Maximization" (ICLR 2019); the settings are the authors' code's
(TakaOsa/adInfoHRL, ``adInfoHRL_TD3_vat_separate.py``, the variant behind the paper's
results), where the HAS comparison does not fix them (networks 2 x 256, batch 256).

- N deterministic option policies mu_o(s) and one twin critic Q(s, a), learnt by TD3
  (TorchRL's ``TD3Loss``): the critic on every transition, with the next action
  mu'_o'(s') of the option o' the gating would draw at s'; each option policy on the
  transitions that the option network assigns to it, o = argmax_o q(o | s, a), every
  ``policy_delay``-th critic update (targets updated then too);
- the option network q(o | s, a), trained to maximise the mutual information between
  options and state-action pairs under advantage-weighted importance
  (:class:`~torchrl_has.objectives.adinfo.OptionLoss`), on the recent transitions;
- the gating policy: o ~ softmax_o Q_1'(s, mu'_o(s)) (argmax when evaluating), chosen
  every ``option_interval`` env steps and kept in between
  (:class:`~torchrl_has.transforms.OptionScheduler` with ``discrete=True`` carries it).

``docs/DESIGN.md`` ("adInfoHRL") lists each choice and its source.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from torchrl_has import _keys
from torchrl_has.agents.base import (
    Algorithm,
    Joint,
    LowHighLearnersMixin,
    OptimizersMixin,
    check_only_sac_settings,
    optimizer_step,
    register,
    scaled_box,
)
from torchrl_has.envs import make_env
from torchrl_has.modules import ObservationNorm, make_critic
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.adinfo import GaussianExploration, OptionActors, OptionGate, OptionNetwork
from torchrl_has.objectives.adinfo import OptionLoss, option_advantage
from torchrl_has.settings import ConfigError, check_range, check_types
from torchrl_has.transforms import OptionScheduler


@dataclass
class AdInfoConfig:
    """adInfoHRL's own settings (the networks' sizes, the batch and tau come from the run).

    Sources: "code" is ``adInfoHRL_TD3_vat_separate.py``'s argparse defaults (the agent
    class's constructor defaults differ and are overridden by them).

    Attributes:
        num_options: N, the number of option policies (code ``--option-num`` 4).
        option_interval: the gating chooses an option every this many env steps and keeps
            it in between (code ``--temporal-num`` 3, training and test).
        mi_weight: lambda, the weight of the mutual-information term (code ``--lambda`` 0.1).
        marginal_weight: c_ent, the weight of the marginal option entropy H(o) within it
            (code ``--c-ent`` 4; IMSAT's mu, Hu et al. 2017, which the paper follows).
        perturbation_weight: c_reg, the weight of the smoothness term KL(q(x) || q(x~))
            (code ``--c-reg`` 1).
        perturbation_scale: the relative noise of x~ = x + scale * eps * |x| (code
            ``--vat-noise`` 0.04).
        reconstruction_weight: the weight of the decoder's absolute reconstruction error of
            (s, a) from the option logits (code: 1, implicit; not in the paper); 0 drops it.
        exploration_noise: std of the Gaussian noise on the actions, as a fraction of the
            action box's half-width (code ``--action-noise`` 0.2, on boxes of half-width 1).
        policy_noise, noise_clip: TD3's target smoothing, in action units (code 0.2, 0.5).
        policy_delay: the option policies and the targets update every this many critic
            updates (code ``--policy-freq`` 2).
        actor_lr, critic_lr, option_lr: Adam rates (code ``--actor-lr``, ``--critic-lr``,
            ``--option-lr``: 1e-3 each).
        gamma: the discount (code 0.99).
        option_window: the option network learns from the last this many env steps (code
            ``--option-batch-size`` 5000: its on-policy buffer, cleared after each round
            of ``--option-update-num`` 4000 updates); the capacity of the ``"high"`` buffer.
    """

    num_options: int = 4
    option_interval: int = 3
    mi_weight: float = 0.1
    marginal_weight: float = 4.0
    perturbation_weight: float = 1.0
    perturbation_scale: float = 0.04
    reconstruction_weight: float = 1.0
    exploration_noise: float = 0.2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    option_lr: float = 1e-3
    gamma: float = 0.99
    option_window: int = 5000

    def validate(self) -> None:
        """Raises a :class:`~torchrl_has.settings.ConfigError` naming the first bad setting."""
        check_types(self)
        check_positive_int("num_options", self.num_options, minimum=2)
        for name in ("option_interval", "policy_delay", "option_window"):
            check_positive_int(name, getattr(self, name))
        for name in ("actor_lr", "critic_lr", "option_lr"):
            check_range(name, getattr(self, name), 0, low_open=True)
        for name in ("mi_weight", "marginal_weight", "perturbation_weight", "perturbation_scale",
                     "reconstruction_weight", "exploration_noise", "policy_noise", "noise_clip"):
            check_range(name, getattr(self, name), 0)
        check_range("gamma", self.gamma, 0, 1, low_open=True)


# what the learners read of a collected step: the TD3 critic and actors the first list,
# the option network (its advantage's TD target included) the second
LOW_KEYS = [_keys.OBSERVATION, _keys.ACTION, ("next", _keys.OBSERVATION), ("next", _keys.REWARD),
            ("next", _keys.DONE), ("next", _keys.TERMINATED)]
HIGH_KEYS = [*LOW_KEYS, _keys.BEHAVIOUR_LOG_PROB]


class AdInfoAgent(LowHighLearnersMixin, OptimizersMixin, nn.Module):
    """adInfoHRL for one env.

    The acting policy is one ``TensorDictSequential``:

        observation norm -> gating (target actors and critic; keeps the option between
        decisions) -> the chosen option's actor -> Gaussian noise (and its log-density)

    The env needs :class:`~torchrl_has.transforms.OptionScheduler` with
    ``(config.num_options, config.option_interval, discrete=True)``; without it the gating
    chooses at every step.

    Learners: ``"low"`` (the TD3 critic, and the option policies every
    ``policy_delay``-th update) on buffer ``"low"``; ``"high"`` (the option network) on
    buffer ``"high"``, which should hold the last ``config.option_window`` steps.

    Args:
        config: the method's settings.
        obs_dim, state_dim: sizes of ``"observation"`` and ``"state"`` (the latter unused:
            the authors' networks read the whole observation).
        action_spec: the env's action box.
        hidden, tau: network sizes and the soft target rate (shared with HAS).

    Example:
        >>> from torchrl.data import Bounded
        >>> agent = AdInfoAgent(AdInfoConfig(num_options=2), obs_dim=4, state_dim=2,
        ...                     action_spec=Bounded(-1.0, 1.0, shape=(2,)), hidden=(16,))
        >>> agent.learners()
        {'low': 'low', 'high': 'high'}
    """

    def __init__(self, config: AdInfoConfig, *, obs_dim: int, state_dim: int, action_spec: Bounded,
                 hidden=(256, 256), tau: float = 0.005) -> None:
        super().__init__()
        config.validate()
        self.config = config
        hidden = tuple(hidden)
        box = scaled_box(action_spec, 1.0)
        act_dim = box.shape[-1]
        self.obs_norm = ObservationNorm(obs_dim)
        self.actors = OptionActors(obs_dim, config.num_options, box, hidden)
        self.td3 = TD3Loss(self.actors, make_critic(obs_dim, act_dim, hidden=hidden), action_spec=box,
                           policy_noise=config.policy_noise, noise_clip=config.noise_clip,
                           loss_function="l2")  # the authors' critic loss: MSE of each head, summed
        self.td3.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
        self.target_updater = SoftUpdate(self.td3, tau=tau)
        # the gating scores options with the target actors and the first target head
        self.gate = OptionGate(self.actors, self.td3.qvalue_network,
                               actor_params=self.td3.target_actor_network_params,
                               critic_params=self.td3.target_qvalue_network_params)
        half = (box.space.high - box.space.low) / 2
        self.noise = GaussianExploration(Composite({_keys.ACTION: box}), sigma=config.exploration_noise,
                                         std=half.tolist())
        self.policy = TensorDictSequential(self.obs_norm, self.gate, self.actors, self.noise)

        self.option_network = OptionNetwork(obs_dim + act_dim, config.num_options, hidden,
                                            decoder=config.reconstruction_weight > 0)
        self.option_loss = OptionLoss(self.option_network, mi_weight=config.mi_weight,
                                      marginal_weight=config.marginal_weight,
                                      perturbation_weight=config.perturbation_weight,
                                      perturbation_scale=config.perturbation_scale,
                                      reconstruction_weight=config.reconstruction_weight)
        def learnable(params):  # the actors' box buffers are in the loss's params too
            return [p for p in params.values(True, True) if isinstance(p, nn.Parameter)]

        self.optimizers = {
            "actor": torch.optim.Adam(learnable(self.td3.actor_network_params), lr=config.actor_lr),
            "critic": torch.optim.Adam(learnable(self.td3.qvalue_network_params), lr=config.critic_lr),
            "option": torch.optim.Adam(list(self.option_network.parameters()), lr=config.option_lr),
        }
        self.register_buffer("_step", torch.zeros((), dtype=torch.long))
        self.register_buffer("_critic_updates", torch.zeros((), dtype=torch.long))

    # --- the training loop's agent interface ------------------------------------------------
    def observe(self, batch: TensorDictBase) -> None:
        """Input statistics."""
        self.obs_norm.update(batch)

    def set_training_step(self, step: int) -> None:
        self._step.fill_(int(step))

    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        """Every env step goes to both buffers; the option network's also keeps the log of
        the behaviour density, log pi(o | s) + log N(eps)."""
        batch = batch.reshape(-1).detach()  # a rollout outside no_grad carries the actors' graph
        low = batch.select(*LOW_KEYS)
        high = low.clone(False)
        high.set(_keys.BEHAVIOUR_LOG_PROB, batch.get(_keys.GATE_LOG_PROB) + batch.get(_keys.NOISE_LOG_PROB))
        return {"low": low, "high": high}

    # --- the learners ---------------------------------------------------------------------
    @torch.no_grad()
    def _next_options(self, batch: TensorDictBase) -> None:
        """("next", "option"): what the gating would draw at s' (the TD target's o')."""
        values = self.gate.option_values(batch.get(("next", _keys.OBSERVATION_NORM)))
        batch.set(("next", _keys.OPTION), OptionGate.choose(values, sample=True))

    def update_low(self, batch: TensorDictBase) -> dict[str, float]:
        """One TD3 critic step; every ``policy_delay``-th, the option policies' step on the
        options q(o | s, a) assigns (argmax) and the soft target update."""
        self.obs_norm(batch)
        self._next_options(batch)
        with torch.no_grad():
            logits = self.option_network(batch.get(_keys.OBSERVATION_NORM), batch.get(_keys.ACTION))
        batch.set(_keys.OPTION, nn.functional.one_hot(logits.argmax(-1), self.config.num_options).float())
        self._critic_updates += 1
        if int(self._critic_updates) % self.config.policy_delay:
            loss, _ = self.td3.value_loss(batch)
            optimizer_step("low", self.optimizers["critic"], loss)
            return {"loss_qvalue": loss.item()}
        out = self.td3(batch)
        # one backward for both: the actor's loss reads detached views of the critic's
        # parameters, which the critic's step would change in place before it ran
        optimizer_step("low", Joint(self.optimizers["actor"], self.optimizers["critic"]),
                       out["loss_actor"] + out["loss_qvalue"])
        self.target_updater.step()
        return {"loss_actor": out["loss_actor"].item(), "loss_qvalue": out["loss_qvalue"].item()}

    def update_high(self, batch: TensorDictBase) -> dict[str, float]:
        """One step of the option network on the advantage-weighted mutual information."""
        self.obs_norm(batch)
        self._next_options(batch)
        advantage = option_advantage(batch, self.td3, self.gate)
        batch.set(_keys.ADVANTAGE, advantage)
        out = self.option_loss(batch)
        optimizer_step("high", self.optimizers["option"], out["loss_option"])
        metrics = {key: value.item() for key, value in out.items()}
        metrics["advantage"] = advantage.mean().item()
        return metrics

    def buffer_capacity(self, name: str, size: int, batch_size: int) -> int:
        """The option network learns from the latest steps only (near on-policy)."""
        return self.config.option_window if name == "high" else size


def _make_env(cfg, *, seed: int, num_envs: int):
    """The gating picks an option every ``option_interval`` steps and keeps it between."""
    env = make_env(cfg.env.task, seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                   max_episode_steps=cfg.env.max_episode_steps)
    env.append_transform(OptionScheduler(cfg.adinfo.num_options, cfg.adinfo.option_interval, discrete=True))
    return env


def _make_agent(cfg, env) -> AdInfoAgent:
    spec = env.observation_spec
    return AdInfoAgent(cfg.adinfo, obs_dim=spec[_keys.OBSERVATION].shape[-1], state_dim=spec[_keys.STATE].shape[-1],
                       action_spec=env.full_action_spec[_keys.ACTION], hidden=cfg.network.hidden, tau=cfg.optim.tau)


def _validate(cfg) -> None:
    check_only_sac_settings(cfg)
    if cfg.her.enabled:
        raise ConfigError("her.enabled", True, "false with algorithm='adinfo' (its option network's "
                          "importance weights hold the behaviour density of the stored goal)",
                          related=("algorithm",))


register(Algorithm("adinfo", make_env=_make_env, make_agent=_make_agent, validate=_validate, sections={"adinfo": AdInfoConfig}))
