"""The algorithms: one agent per file, each registered in :data:`ALGORITHMS` on import.

- :mod:`~torchrl_has.agents.base`: the :class:`Agent` contract the training loop calls, the
  registry, and the parts every agent shares;
- :mod:`~torchrl_has.agents.has`: HAS (and its ablations, HIDIO's scheduling, HAS-CO);
- :mod:`~torchrl_has.agents.sac`: flat SAC and SACR;
- :mod:`~torchrl_has.agents.hiro`: HIRO and HRAC;
- :mod:`~torchrl_has.agents.moc`: MOC;
- :mod:`~torchrl_has.agents.ppo`: flat PPO, MOC's learner without options (its control);
- :mod:`~torchrl_has.agents.adinfo`: adInfoHRL.
"""

from torchrl_has.agents.base import ALGORITHMS, Agent, Algorithm, NonFiniteError, algorithm, register
from torchrl_has.agents.has import HASAgent, HASConfig, make_has_env
from torchrl_has.agents.sac import FlatSACAgent, SACConfig
from torchrl_has.agents.hiro import HIROAgent, HIROConfig, make_hiro_env, subgoal_indices
from torchrl_has.agents.moc import MOCAgent, MOCConfig
from torchrl_has.agents.ppo import PPOAgent
from torchrl_has.agents.adinfo import AdInfoAgent, AdInfoConfig

__all__ = [
    "ALGORITHMS", "AdInfoAgent", "AdInfoConfig", "Agent", "Algorithm", "FlatSACAgent", "HASAgent",
    "HASConfig", "HIROAgent", "HIROConfig", "MOCAgent", "MOCConfig", "NonFiniteError", "PPOAgent", "SACConfig",
    "algorithm", "make_has_env", "make_hiro_env", "register", "subgoal_indices",
]
