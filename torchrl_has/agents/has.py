"""The HAS agent: the three learners, their losses and optimisers, and the acting policy.

:class:`HASAgent` wires the modules the way the paper's Fig. 2 does (``docs/DESIGN.md``, "One env step (Fig. 2)"),
for users who want HAS as a whole; every part stays a plain TorchRL module that can be
taken into another graph. The acting policy is one ``TensorDictSequential``

    observation norm -> option policy pi_O (run at decision steps only) -> termination
    -> intra-option policy pi_o

so any TorchRL collector, multi-process ones included, carries all the weights (the
termination's view of the high-level critic and its training-step counter among them).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate, ValueEstimators

from torchrl_has import _keys
from torchrl_has.config import NetworkConfig, OptimConfig, check_hidden
from torchrl_has.modules import (
    DecisionGate,
    FixedSkill,
    HASTermination,
    IntrinsicReward,
    ObservationNorm,
    OptionDiscriminator,
    OptionDisplacement,
    TerminationNetwork,
    make_critic,
    make_discrete_critic,
    make_intra_option_policy,
    make_option_policy,
)
from torchrl_has.agents.base import (
    AgentDefaultsMixin,
    Algorithm,
    OptimizersMixin,
    adam,
    check_only_sac_settings,
    optimizer_step,
    register,
    scaled_box,
)
from torchrl_has.data import TransitionBuilder
from torchrl_has.modules._nets import check_positive_int
from torchrl_has.modules.discriminator import INPUT_FORMS
from torchrl_has.modules.termination import EVAL_SWITCHES, MODES, GapScale
from torchrl_has.objectives.fast import FastSACLoss, ForeachSoftUpdate
from torchrl_has.envs import FETCH_TASKS, MAZE_TASKS, POINT_MASS_TASKS, _canonical_task, make_env
from torchrl_has.settings import ConfigError, check_range, check_types
from torchrl_has.transforms import OptionScheduler
from torchrl_has.objectives import (
    DiscreteHighLevelSACLoss,
    DiscriminatorLoss,
    HighLevelSACLoss,
    LowLevelSACLoss,
    TerminationLoss,
)

BETA_SCALES = ("none", "q_gap")
LOW_LEVEL_INPUTS = ("observation", "state")
LOW_LEVEL_SKILLS = ("learned", "fixed")

# ``low_level.action_scale`` where the run leaves it unset: the share of the action box that
# holds on each family of tasks (docs/RESULTS.md, "Defaults across tasks"). Half the box on the
# Fetch arm, whose goals lie within 15 cm and whose whole box overshoots the 5 cm goal region;
# the whole box where goals lie far from the start (the point tasks, the mazes), which half-box
# skills rarely reach while options are still random.
TASK_ACTION_SCALE: dict[str, float] = {
    **{task: 0.5 for task in FETCH_TASKS},
    **{task: 1.0 for task in POINT_MASS_TASKS},
    **{task: 1.0 for task in MAZE_TASKS},
}
# an agent built without a task (a bare LowLevelConfig): the Fetch value
DEFAULT_ACTION_SCALE = 0.5


def skill_action_scale(task: str | None) -> float:
    """The skills' share of the action box on ``task`` where ``low_level.action_scale`` is
    unset (:data:`TASK_ACTION_SCALE`; a Fetch id such as ``"FetchPush-v4"`` is its task's).

    Example:
        >>> skill_action_scale("FetchReach"), skill_action_scale("PointMaze_UMaze"), skill_action_scale(None)
        (0.5, 1.0, 0.5)
    """
    if task is None:
        return DEFAULT_ACTION_SCALE
    return TASK_ACTION_SCALE[_canonical_task(task)]


@dataclass
class SchedulerConfig:
    """The options and their scheduling (``scheduler:`` of the recipe's config).

    Defaults are the paper's (k) except where its literal reading did not learn FetchReach,
    and measured choices where it is silent (``docs/RESULTS.md``): 3-D options, the
    scale-free switch, the incentive's +1 sign at eta = 1 for 0.8 of training and in the
    Eq. 6 target, the time limit's cut segment dropped. ``recipes/variant/has_paper.yaml``
    sets back the paper's literal reading of each.

    Attributes:
        option_dim: option dimension n (number of options N when ``discrete``); 3, the
            gripper's motion on Fetch.
        k: intra-option step (a decision every k env steps).
        termination: ``"adaptive"`` (HAS), ``"always"`` (static scheduling, HIDIO-like) or
            ``"learned"`` (HAS-CO; needs ``discrete``).
        discrete: one-hot options (HAS-CO).
        eta, ell, incentive_sign: the interruption incentive of Eq. 8: its size, its duration
            as a fraction of training, and its sign (+1: switch more early on; -1: the
            printed sign of Eq. 8).
        incentive_in_target: ``False`` (the first reading, ``docs/DESIGN.md`` "The Eq. 6
            target and the incentive"): the Eq. 6 target's beta has no incentive, so the
            critic learns the value of the scheduler without it, off the data of the
            scheduler with it. ``True``: the target's beta is the acting beta_eta, the value
            of the scheduler that collects the data.
        beta_temperature: tau of Eq. 4, beta = sigmoid((Q+ - Q-)/tau).
        beta_scale: ``"none"``: beta = sigmoid((Q+ - Q-)/tau), the paper's at tau = 1;
            ``"q_gap"``: the gap is divided by a running mean of |Q+ - Q-| too
            (:class:`~torchrl_has.modules.GapScale`), a reading of Eq. 4 that does not
            depend on the reward's scale. Only the adaptive termination has a beta to
            scale: with ``"always"`` or ``"learned"`` the setting has no effect.
        xi: HAS-CO's termination margin.
        cut_segments: ``"drop"``: the last segment of an episode whose time limit is not
            a multiple of k (Fetch's 50 at k = 3: 2 steps) is not stored as a high-level
            transition; ``"keep"`` (the paper, read literally): it is one, bootstrapped at
            the limit (:class:`~torchrl_has.data.TransitionBuilder`; keeping it slowed
            FetchReach, ``docs/RESULTS.md``, "Dropping the cut segment").
    """

    option_dim: int = 3
    k: int = 3
    termination: Literal[MODES] = "adaptive"
    discrete: bool = False
    eta: float = 1.0
    ell: float = 0.8
    incentive_sign: Literal[-1, 1] = 1
    incentive_in_target: bool = True
    beta_temperature: float = 1.0
    beta_scale: Literal[BETA_SCALES] = "q_gap"
    xi: float = 0.01
    cut_segments: Literal["drop", "keep"] = "drop"

    def validate(self) -> None:
        check_positive_int("option_dim", self.option_dim)
        check_positive_int("k", self.k)
        if self.discrete and self.termination == "adaptive":
            raise ConfigError(
                "termination", self.termination,
                "'learned' (HAS-CO) or 'always' with discrete=True: 'adaptive' (Eq. 4) compares "
                "Q(s,o+) and Q(s,o-) of continuous options", related=("discrete",))
        if self.termination == "learned" and not self.discrete:
            raise ConfigError("termination", self.termination,
                              "used with discrete=True: 'learned' is HAS-CO's", related=("discrete",))
        check_range("eta", self.eta, 0, 1)
        check_range("ell", self.ell, 0, 1)
        check_range("beta_temperature", self.beta_temperature, 0, low_open=True)
        check_range("xi", self.xi, 0)

    @property
    def keeps_options(self) -> bool:
        """Whether a decision may keep o- (only the adaptive termination's does)."""
        return self.termination == "adaptive"

    def high_loss_kwargs(self) -> dict:
        """:class:`~torchrl_has.objectives.HighLevelSACLoss`'s arguments for this scheduler:
        the Eq. 6 target's beta as the acting termination computes it."""
        return dict(temperature=self.beta_temperature, keeps_options=self.keeps_options,
                    gap_scale=GapScale() if self.beta_scale == "q_gap" and self.keeps_options else None)

    def termination_kwargs(self, *, total_steps: int, eval_switch: str = "sample") -> dict:
        """:class:`~torchrl_has.modules.HASTermination`'s arguments for this scheduler
        (``total_steps``: T of Eq. 8, the run's budget; ``eval_switch``: ``eval.switch``)."""
        return dict(mode=self.termination, eta=self.eta, ell=self.ell, incentive_sign=self.incentive_sign,
                    total_steps=total_steps, temperature=self.beta_temperature, eval_switch=eval_switch)


@dataclass
class LowLevelConfig:
    """The intra-option policy pi_o (``low_level:`` of the recipe's config).

    Attributes:
        input: what the intra-option policy and its critic see besides the option:
            ``"state"`` (the goal-free state, as the discriminator; the low level's reward
            ignores the goal) or ``"observation"`` (state and goal, the paper's).
        action_scale: the intra-option policy acts in this fraction of the env's action
            box, around its centre (1: the whole box, the paper's). It bounds how far a
            skill moves per step. ``None`` (the default): the task's value,
            :func:`skill_action_scale` (0.5 on the Fetch tasks, 1.0 on the point tasks and
            the mazes), which a run's :class:`~torchrl_has.train.TrainConfig` writes in for
            its ``env.task``; :meth:`scale` reads it.
        alpha: ``None``: the low level's entropy coefficient is tuned to SAC's target
            entropy from ``optim.alpha_init``; a number: it is fixed there (HIDIO's low
            level uses a fixed 0.01), so the skills' action noise does not grow while the
            discriminator sharpens.
        skills: ``"learned"`` (HAS): the intra-option policy is learned on the
            discriminator's intrinsic reward; ``"fixed"``: a control without the layer of
            learned skills, the option read as the action's command
            (:class:`~torchrl_has.modules.FixedSkill`: a[:n] = the scaled box's centre +
            half-width * o), so no low level or discriminator is built or trained and only
            the high level learns. Needs continuous options with n at most the action's size.
        hidden: the hidden layer sizes of the intra-option policy and its critic (``None``:
            ``network.hidden``, the size of every network). The skills may not need the
            high level's width, and their updates are the cost HAS adds to flat SAC.
    """

    input: Literal[LOW_LEVEL_INPUTS] = "state"
    action_scale: float | None = None
    alpha: float | None = None
    skills: Literal[LOW_LEVEL_SKILLS] = "learned"
    hidden: tuple[int, ...] | None = None

    def for_task(self, task: str | None) -> LowLevelConfig:
        """This config with an unset ``action_scale`` replaced by ``task``'s value."""
        if self.action_scale is not None:
            return self
        return replace(self, action_scale=skill_action_scale(task))

    @property
    def scale(self) -> float:
        """The action scale in force (an unset one: :data:`DEFAULT_ACTION_SCALE`)."""
        return DEFAULT_ACTION_SCALE if self.action_scale is None else self.action_scale

    def validate(self) -> None:
        if self.action_scale is not None:
            check_range("action_scale", self.action_scale, 0, 1, low_open=True)
        if self.alpha is not None:
            check_range("alpha", self.alpha, 0, low_open=True)
        check_hidden("hidden", self.hidden)


@dataclass
class DiscriminatorConfig:
    """The discriminator q_psi (``discriminator:`` of the recipe's config).

    Attributes:
        input: ``"displacement"`` (s' - s at the option's start: anchored skills, whose kept
            option holds the place it leads to; the intra-option policy and its critic then
            also read the state's displacement since the option started, so that their
            reward is Markov, and the scheduler carries the option's origin),
            ``"state_difference"`` (s' - s), ``"state"`` (s', the paper's) or
            ``"state_action"`` (s', a; HIDIO's).
        learn_std: learn the discriminator's diagonal std (else fixed).
        hidden: its hidden layer sizes (``None``: ``network.hidden``).
    """

    input: Literal[INPUT_FORMS] = "displacement"
    learn_std: bool = True
    hidden: tuple[int, ...] | None = None

    def validate(self) -> None:
        check_hidden("hidden", self.hidden)


@dataclass
class HASConfig:
    """Everything a HAS agent reads: its own sections (the ``scheduler``, ``low_level`` and
    ``discriminator`` that only HAS's variants load) and the shared ``network`` and
    ``optim``; :meth:`of` takes them from a run's :class:`~torchrl_has.train.TrainConfig`.

    Attributes:
        eval_switch: ``eval.switch``: ``"sample"``: evaluation switches with probability
            beta; ``"greedy"``: iff beta > 0.5.
        total_steps: T of Eq. 8, the training budget in env steps.

    Example:
        >>> HASConfig(scheduler=SchedulerConfig(option_dim=6), network=NetworkConfig(hidden=(64,))).scheduler.k
        3
    """

    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    low_level: LowLevelConfig = field(default_factory=LowLevelConfig)
    discriminator: DiscriminatorConfig = field(default_factory=DiscriminatorConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    eval_switch: Literal[EVAL_SWITCHES] = "sample"
    total_steps: int = 100_000

    @classmethod
    def of(cls, cfg, *, total_steps: int | None = None) -> HASConfig:
        """The HAS settings of run ``cfg`` (T: its ``collector.total_frames`` unless given)."""
        return cls(scheduler=cfg.scheduler, low_level=cfg.low_level.for_task(cfg.env.task),
                   discriminator=cfg.discriminator,
                   network=cfg.network, optim=cfg.optim, eval_switch=cfg.eval.switch,
                   total_steps=cfg.collector.total_frames if total_steps is None else total_steps)

    def validate(self) -> None:
        """Raises a :class:`~torchrl_has.settings.ConfigError` (a ValueError) naming the
        first setting whose type (its annotation) or range is wrong, by its path
        (``scheduler.k``)."""
        check_types(self)
        for name in ("scheduler", "low_level", "discriminator", "network", "optim"):
            try:
                getattr(self, name).validate()
            except ConfigError as err:
                raise err.within(name) from None
        check_positive_int("total_steps", self.total_steps)
        if self.low_level.skills == "fixed" and self.scheduler.discrete:
            raise ConfigError("low_level.skills", "fixed",
                              "'learned' with scheduler.discrete=True: a fixed skill reads a continuous "
                              "option as the action's command", related=("scheduler.discrete",))
        if self.discriminator.input == "displacement" and self.scheduler.discrete:
            raise ConfigError("discriminator.input", "displacement",
                              "one of the other forms with scheduler.discrete=True: the value of a kept "
                              "anchored option needs a critic of (s, o, displacement), which "
                              "HAS-CO's Q(s, .) is not", related=("scheduler.discrete",))


class HASAgent(AgentDefaultsMixin, OptimizersMixin, nn.Module):
    """All HAS modules and learners for one env.

    Args:
        config: the :class:`HASConfig`.
        obs_dim: size of ``"observation"`` (what the agent sees).
        state_dim: size of ``"state"`` (what the discriminator reads).
        action_spec: the env's action spec (a ``Bounded`` box).
        segment_goals: the high-level transitions carry their segment's achieved goals,
            for hindsight relabelling (:class:`~torchrl_has.data.GoalRelabelBuffer`);
            with ``cut_segments="drop"`` the cut segments then come marked
            (``("next", "segment_cut")``), for that buffer's ``drop_cut=True``.
        fast_losses: compute the continuous SAC losses with
            :class:`~torchrl_has.objectives.fast.FastSACLoss` and update the targets
            with :class:`~torchrl_has.objectives.fast.ForeachSoftUpdate` (the same
            losses, gradients and targets as the TorchRL modules, the gradients written
            by hand for this library's networks; each SAC update 1.4-1.6x the stock
            ``SACLoss`` update's speed on this CPU); ``False``: the loss modules and
            ``SoftUpdate`` (the reference path).

    Example:
        >>> from torchrl.data import Bounded
        >>> config = HASConfig(SchedulerConfig(option_dim=3), LowLevelConfig(input="observation"),
        ...                    DiscriminatorConfig(input="state_difference"))
        >>> agent = HASAgent(config, obs_dim=4, state_dim=2, action_spec=Bounded(-1.0, 1.0, shape=(2,)))
        >>> [type(m).__name__ for m in agent.policy.module]
        ['ObservationNorm', 'DecisionGate', 'HASTermination', 'ProbabilisticActor']
    """

    def __init__(
        self,
        config: HASConfig,
        obs_dim: int,
        state_dim: int,
        action_spec: Bounded,
        *,
        segment_goals: bool = False,
        fast_losses: bool = True,
    ):
        super().__init__()
        config.validate()
        self.config = config
        self._segment_goals, self._fast_losses = segment_goals, fast_losses
        # built in this order: each part's parameters are drawn from the seeded RNG in turn
        low_input = self._build_norms(obs_dim, state_dim)
        self._build_high_level(obs_dim)
        low_spec = scaled_box(action_spec, config.low_level.scale)
        if self.fixed_skills:
            self._build_fixed_skills(low_spec)
        else:
            self._build_low_level(state_dim, action_spec.shape[-1], low_spec, *low_input)
        self._build_learners()

    # --- what __init__ builds ---------------------------------------------------------------
    def _build_norms(self, obs_dim: int, state_dim: int) -> tuple[str, int]:
        """The input norms (and anchored skills' displacements); returns the low level's
        input key and size."""
        # network.observation_norm=false: every network reads the raw observation (state)
        standardise = self.config.network.observation_norm
        self.obs_norm = ObservationNorm(obs_dim, enabled=standardise)
        # goal-free skills: the low level reads the standardised state instead
        goal_free = self.config.low_level.input == "state"
        self.state_norm = (
            ObservationNorm(state_dim, in_key=_keys.STATE, out_key=_keys.STATE_NORM, enabled=standardise)
            if goal_free else None
        )
        # anchored skills: both levels' critics and the low level's actor also read how far
        # the option has gone (the standardised displacement since its start; uncentred, so
        # a fresh option's 0 stays 0); o-'s, were it kept, for the termination
        self.displacement = OptionDisplacement() if self.anchored else None
        self.prev_displacement = OptionDisplacement(of="previous") if self.anchored else None
        self.displacement_norm = self.prev_displacement_norm = None
        if self.anchored:
            self.displacement_norm = ObservationNorm(
                state_dim, in_key=_keys.OPTION_DISPLACEMENT, out_key=_keys.OPTION_DISPLACEMENT_NORM, center=False
            )
            self.prev_displacement_norm = ObservationNorm(
                state_dim, in_key=_keys.PREV_OPTION_DISPLACEMENT,
                out_key=_keys.PREV_OPTION_DISPLACEMENT_NORM, center=False,
            )
            self.prev_displacement_norm.norm = self.displacement_norm.norm  # one set of statistics
        # what the critics and the low level's actor read besides their inputs (keys, size)
        self._context = ([_keys.OPTION_DISPLACEMENT_NORM], state_dim) if self.anchored else ([], 0)
        return (_keys.STATE_NORM, state_dim) if goal_free else (_keys.OBSERVATION_NORM, obs_dim)

    def _build_high_level(self, obs_dim: int) -> None:
        """pi_O, the high-level critic and loss, and the termination (HAS-CO: discrete
        options and the termination network)."""
        config, scheduler = self.config, self.config.scheduler
        n, hidden = scheduler.option_dim, tuple(config.network.hidden)
        self.option_policy = make_option_policy(obs_dim, n, discrete=scheduler.discrete, hidden=hidden)
        termination_kwargs = scheduler.termination_kwargs(total_steps=config.total_steps,
                                                          eval_switch=config.eval_switch)
        self.termination_loss = None
        if scheduler.discrete:
            self.termination_network = TerminationNetwork(obs_dim, n, hidden)
            self.high_loss = DiscreteHighLevelSACLoss(
                self.option_policy,
                make_discrete_critic(obs_dim, n, hidden=hidden),
                self.termination_network,
                num_options=n,
                alpha_init=config.optim.alpha_init,
                loss_function=config.optim.critic_loss,
            )
            self.termination = HASTermination(termination_network=self.termination_network, **termination_kwargs)
            if scheduler.termination == "learned":
                self.termination_loss = TerminationLoss(
                    self.termination_network, self.high_loss, xi=scheduler.xi
                )
        else:
            context, context_dim = self._context
            self.high_loss = HighLevelSACLoss(
                self.option_policy,
                make_critic(obs_dim, n, hidden=hidden, input_key=_keys.OPTION,
                            extra_keys=context, extra_dim=context_dim),
                context_key=context[0] if context else None,
                # static scheduling never keeps an option at a decision: its V(s') is o+'s
                **scheduler.high_loss_kwargs(),
                alpha_init=config.optim.alpha_init,
                loss_function=config.optim.critic_loss,
            )
            self.termination = HASTermination.from_loss(
                self.high_loss, in_target=scheduler.incentive_in_target, **termination_kwargs
            )
        self.high_loss.make_value_estimator(ValueEstimators.TD0, gamma=config.optim.gamma_high)

    def _build_low_level(self, state_dim: int, action_dim: int, low_spec: Bounded,
                         low_obs_key: str, low_obs_dim: int) -> None:
        """pi_o and its critic and loss on the intrinsic reward; the discriminator q_psi."""
        config = self.config
        low_alpha = config.low_level.alpha
        n = config.scheduler.option_dim
        hidden = tuple(config.low_level.hidden or config.network.hidden)
        # anchored skills: the low level's reward depends on the displacement too
        context, context_dim = self._context
        self.intra_policy = make_intra_option_policy(
            low_obs_dim, n, low_spec, hidden=hidden, obs_key=low_obs_key,
            extra_keys=context, extra_dim=context_dim,
        )
        self.low_loss = LowLevelSACLoss(
            self.intra_policy,
            make_critic(
                low_obs_dim, action_dim, hidden=hidden, obs_key=low_obs_key,
                extra_keys=[_keys.OPTION, *context], extra_dim=n + context_dim,
            ),
            action_spec=low_spec,
            alpha_init=config.optim.alpha_init if low_alpha is None else low_alpha,
            fixed_alpha=low_alpha is not None,
            loss_function=config.optim.critic_loss,
        )
        self.low_loss.make_value_estimator(ValueEstimators.TD0, gamma=config.optim.gamma_low)
        self.discriminator = OptionDiscriminator(
            state_dim,
            n,
            input_form=config.discriminator.input,
            action_dim=action_dim,
            discrete=config.scheduler.discrete,
            hidden=tuple(config.discriminator.hidden or config.network.hidden),
            learn_std=config.discriminator.learn_std,
        )
        self.intrinsic_reward = IntrinsicReward(self.discriminator)
        self.discriminator_loss = DiscriminatorLoss(self.discriminator)

    def _build_fixed_skills(self, low_spec: Bounded) -> None:
        """The control without learned skills: pi_o is :class:`FixedSkill`, and the high
        level (with HAS-CO's termination, were it discrete) is the only learner."""
        n = self.config.scheduler.option_dim
        if n > low_spec.shape[-1]:
            raise ConfigError("scheduler.option_dim", n, f"at most the action's size ({low_spec.shape[-1]}) "
                              "with low_level.skills='fixed'", related=("low_level.skills",))
        self.intra_policy = FixedSkill(n, low_spec)
        self.low_loss = self.discriminator = self.intrinsic_reward = self.discriminator_loss = None

    def _build_learners(self) -> None:
        """The acting policy, the transition builder, and each learner's target updater,
        optimiser and loss path."""
        config, fast = self.config, self._fast_losses
        losses = {"high": self.high_loss} if self.low_loss is None else {"high": self.high_loss, "low": self.low_loss}
        # SACLoss registers its target-entropy buffer on first use; make it exist now so a
        # fresh agent loads a trained agent's state_dict.
        for loss in losses.values():
            _ = loss.target_entropy
        self.builder = self._builder(config)
        self.policy = TensorDictSequential(
            *self._norms(), *self._displacement_modules("previous"), DecisionGate(self.option_policy),
            self.termination, *self._displacement_modules("active"), self.intra_policy,
        )
        updater = ForeachSoftUpdate if fast else SoftUpdate
        self.target_updaters = {name: updater(loss, tau=config.optim.tau) for name, loss in losses.items()}
        self.optimizers = {name: adam(loss.parameters(), config.optim.lr) for name, loss in losses.items()}
        if self.discriminator is not None:
            self.optimizers["discriminator"] = adam(self.discriminator.parameters(), config.optim.lr)
        if self.termination_loss is not None:
            self.optimizers["termination"] = adam(self.termination_network.parameters(), config.optim.lr)
        # the loss modules stay the reference (and the HAS-CO discrete high level's path)
        self._low_forward = None if self.low_loss is None else (
            FastSACLoss(self.low_loss) if fast else self.low_loss)
        self._high_forward = (
            FastSACLoss(self.high_loss)
            if fast and isinstance(self.high_loss, HighLevelSACLoss)
            else self.high_loss
        )

    def _builder(self, config: HASConfig) -> TransitionBuilder:
        # relabelling finds an episode's end by its cut segment: marked, the buffer drops it
        scheduler = config.scheduler
        cut = "mark" if self._segment_goals and scheduler.cut_segments == "drop" else scheduler.cut_segments
        return TransitionBuilder(scheduler.k, segment_goals=self._segment_goals, cut_segments=cut)

    @property
    def fixed_skills(self) -> bool:
        """The control without learned skills (``low_level_skills="fixed"``)."""
        return self.config.low_level.skills == "fixed"

    @property
    def anchored(self) -> bool:
        """Anchored skills (``discriminator_input="displacement"``): the env must carry the
        option's origin (``OptionScheduler(..., origin_key="state")``)."""
        return self.config.discriminator.input == "displacement"

    def _displacement_modules(self, of: str) -> list:
        if self.displacement is None:
            return []
        if of == "previous":
            return [self.prev_displacement, self.prev_displacement_norm]
        return [self.displacement, self.displacement_norm]

    # --- data statistics --------------------------------------------------------------------
    def observe(self, batch: TensorDictBase) -> None:
        """Adds a collected batch of env steps to the running input statistics."""
        for norm in self._norms():
            norm.update(batch)
        if self.displacement is not None:
            self.displacement_norm.update(self.displacement(batch.exclude("next")))
        if self.discriminator is not None:
            self.discriminator.update_norm(batch)

    def set_training_step(self, step: int) -> None:
        """t of the interruption incentive: the global env-step count."""
        self.termination.set_training_step(step)

    # --- data: per-step and per-decision transitions ---------------------------------------
    def transitions(self, batch: TensorDictBase) -> dict[str, TensorDictBase]:
        """Splits a collector batch into the low-level and high-level transitions."""
        low, high = self.builder(batch)
        return {"high": high} if self.fixed_skills else {"low": low, "high": high}

    def learners(self) -> dict[str, str]:
        """Learner name -> the replay buffer it samples from."""
        if self.fixed_skills:
            return {"high": "high"}
        return {"low": "low", "high": "high", "discriminator": "low"}

    def sample_keys(self) -> dict[str, list]:
        """Replay buffer -> the stored keys its learners read: the losses' inputs, and the
        raw inputs of the observation norm and the intrinsic reward (which a sampled batch
        gets computed from them). A batch of these keys updates every learner."""
        def raw_inputs(norm):
            return [key for k in norm.in_keys
                    for key in (k, ("next", k) if isinstance(k, str) else ("next", *k))]

        high = list(self.high_loss.in_keys)
        if self.displacement is not None:
            high += [*self.displacement.in_keys, ("next", _keys.STATE)]
        if self.termination_loss is not None:
            high += self.termination_loss.in_keys
        high = list(dict.fromkeys([*raw_inputs(self.obs_norm), *high]))
        if self.fixed_skills:
            return {"high": high}
        low = [*self.low_loss.in_keys, *self.intrinsic_reward.in_keys, *self.discriminator_loss.in_keys]
        if self.displacement is not None:
            low += [*self.displacement.in_keys, ("next", _keys.STATE)]
        return {"low": list(dict.fromkeys([*raw_inputs(self._low_norm()), *low])),
                "high": high}

    def normalize(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes every standardised input the networks read (``observation_norm``, and
        ``state_norm`` for goal-free skills), at the root and in ``"next"``."""
        for norm in self._norms():
            norm(tensordict)
        return tensordict

    def _norms(self) -> list[ObservationNorm]:
        return [self.obs_norm] if self.state_norm is None else [self.obs_norm, self.state_norm]

    def _low_norm(self) -> ObservationNorm:
        """The norm of the low level's input (the goal-free state's, or the observation's)."""
        return self.obs_norm if self.state_norm is None else self.state_norm

    def update(self, name: str, batch: TensorDictBase) -> dict[str, float]:
        """One update of learner ``name`` on a sampled batch."""
        return getattr(self, f"update_{name}")(batch)

    def builder_state(self) -> dict:
        return self.builder.state_dict()

    def load_builder_state(self, state: dict) -> None:
        self.builder.load_state_dict(state)

    def buffer_capacity(self, name: str, size: int, batch_size: int) -> int:
        """The high level stores one transition per decision (every ``k`` env steps)."""
        return max(size // self.config.scheduler.k, batch_size) if name == "high" else size

    def relabel_drops_cut(self, name: str) -> bool:
        """The dropped cut segments reach the high-level buffer marked (``segment_goals``)."""
        return name == "high" and self.config.scheduler.cut_segments == "drop"

    def step_metrics(self) -> dict[str, float]:
        return {"has/incentive": self.termination.incentive()}

    # --- the three (four) learners --------------------------------------------------------
    def _step(self, name: str, loss: torch.Tensor) -> None:
        optimizer_step(name, self.optimizers[name], loss)

    def update_low(self, batch: TensorDictBase) -> dict[str, float]:
        """One SAC step of pi_o on the intrinsic reward, relabelled with the current q_psi."""
        self._low_norm()(batch)
        if self.displacement is not None:
            self.displacement_norm(self.displacement(batch))
        self.intrinsic_reward(batch)
        out = self._low_forward(batch)
        self._step("low", out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"])
        self.target_updaters["low"].step()
        return {
            "loss_actor": out["loss_actor"].item(),
            "loss_qvalue": out["loss_qvalue"].item(),
            "alpha": out["alpha"].item(),
            "intrinsic_reward": batch.get(("next", _keys.INTRINSIC_REWARD)).mean().item(),
        }

    def update_high(self, batch: TensorDictBase) -> dict[str, float]:
        """One SAC step of pi_O and Q with the Eq. 6 target (and HAS-CO's termination)."""
        self.obs_norm(batch)
        if self.displacement is not None:
            # d_t of o_t at s_t, and d' of o_t kept at s' (the segment's end)
            self.displacement_norm(self.displacement(batch))
        out = self._high_forward(batch)
        self._step("high", out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"])
        self.target_updaters["high"].step()
        metrics = {
            "loss_actor": out["loss_actor"].item(),
            "loss_qvalue": out["loss_qvalue"].item(),
            "alpha": out["alpha"].item(),
        }
        gap_scale = getattr(self.high_loss, "gap_scale", None)
        if gap_scale is not None:
            metrics["gap_scale"] = gap_scale.value().item()
        if self.termination_loss is not None:
            term = self.termination_loss(batch)
            self._step("termination", term["loss_termination"])
            metrics["loss_termination"] = term["loss_termination"].item()
        return metrics

    def update_discriminator(self, batch: TensorDictBase) -> dict[str, float]:
        """One maximum-likelihood step of q_psi."""
        out = self.discriminator_loss(batch)
        self._step("discriminator", out["loss_discriminator"])
        return {
            "loss": out["loss_discriminator"].item(),
            "log_prob": out["discriminator_log_prob"].item(),
        }



def make_has_env(task: str, agent: HASConfig, *, seed: int, num_envs: int, reward: str = "goal",
                 max_episode_steps: int | None = None, reward_scale: float = 0.1):
    """The task's env with the HAS scheduler transform appended."""
    env = make_env(task, seed=seed, num_envs=num_envs, reward=reward, max_episode_steps=max_episode_steps,
                   reward_scale=reward_scale)
    scheduler = agent.scheduler
    # anchored skills: the env carries each option's origin state too
    origin = _keys.STATE if agent.discriminator.input == "displacement" else None
    env.append_transform(OptionScheduler(scheduler.option_dim, scheduler.k, discrete=scheduler.discrete,
                                         origin_key=origin))
    return env


def _make_env(cfg, *, seed: int, num_envs: int):
    return make_has_env(cfg.env.task, HASConfig.of(cfg), seed=seed, num_envs=num_envs, reward=cfg.env.reward,
                        max_episode_steps=cfg.env.max_episode_steps, reward_scale=cfg.env.reward_scale)


def build_has_agent(config: HASConfig, env, *, segment_goals: bool = False) -> HASAgent:
    """HAS sized from ``env``'s specs."""
    spec = env.observation_spec
    return HASAgent(config, obs_dim=spec[_keys.OBSERVATION].shape[-1], state_dim=spec[_keys.STATE].shape[-1],
                    action_spec=env.full_action_spec[_keys.ACTION], segment_goals=segment_goals)


def _make_agent(cfg, env) -> HASAgent:
    return build_has_agent(HASConfig.of(cfg), env, segment_goals=cfg.her.enabled)


def _validate(cfg) -> None:
    # HAS takes the reward's scale, the critic loss and raw observations as flat SAC does
    check_only_sac_settings(cfg, conventions=True)
    HASConfig.of(cfg).validate()


register(Algorithm("has", make_env=_make_env, make_agent=_make_agent, validate=_validate,
                   sections={"scheduler": SchedulerConfig, "low_level": LowLevelConfig,
                             "discriminator": DiscriminatorConfig}))
