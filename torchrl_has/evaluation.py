"""Evaluation episodes with deterministic policies (``docs/DESIGN.md``, "Evaluation").

Both policies act with their means; the switch is still sampled from beta (without the
interruption incentive): the softmax's randomness is the scheduling method itself.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_has import _keys
from torchrl_has.data.transitions import option_run_lengths, switch_rate


def first_episodes(rollout: TensorDictBase) -> list[TensorDictBase]:
    """Splits a ``[B, T]`` (or ``[T]``) rollout into each env's first complete episode."""
    if rollout.ndim == 1:
        rollout = rollout.unsqueeze(0)
    done = rollout.get(("next", _keys.DONE)).reshape(rollout.shape)
    episodes = []
    for b in range(rollout.shape[0]):
        ends = done[b].nonzero()
        if len(ends):
            episodes.append(rollout[b, : int(ends[0]) + 1])
    return episodes


def episode_metrics(episodes: list[TensorDictBase]) -> dict[str, float]:
    """Success rate, mean return, option length and switch rate over whole episodes.

    An episode succeeds when the goal holds at its last step (no penalty there).
    ``reach_rate`` is the share of episodes in which the goal held at some step, and
    ``hold_rate`` the share of steps from the first such step to the episode's end at which
    it held (over the episodes that reached it; absent if none did): a policy that finds the
    goal but drifts off it again has a reach rate above its success rate and a hold rate
    below 1.

    ``literal_success_rate`` is Sec. 4.1's success read literally: "successful if it is not
    punished at the end of the maximum episode step", the share of episodes whose last
    reward is no penalty. Under the goal reward it is the success rate; under
    ``env.reward=contact`` it also counts an episode whose last step moves the object.
    """
    if not episodes:
        return {}
    inside = [ep.get(("next", _keys.IS_SUCCESS)).reshape(-1).bool() for ep in episodes]
    success = [float(h[-1]) for h in inside]
    rewards = [ep.get(("next", _keys.REWARD)).reshape(-1) for ep in episodes]
    returns = [float(r.sum()) for r in rewards]
    # the penalty is -reward_scale (0.1); a float tolerance far below it
    unpunished = [float(r[-1] > -1e-6) for r in rewards]
    held = [h[int(h.nonzero()[0]):].float().mean().item() for h in inside if h.any()]
    metrics = {
        "success_rate": sum(success) / len(success),
        "literal_success_rate": sum(unpunished) / len(unpunished),
        "reach_rate": len(held) / len(episodes),
        "return": sum(returns) / len(returns),
        "episode_length": sum(ep.numel() for ep in episodes) / len(episodes),
    }
    if held:
        metrics["hold_rate"] = sum(held) / len(held)
    if _keys.OPTION in episodes[0].keys():
        lengths = torch.cat([option_run_lengths(ep) for ep in episodes])
        rates = [switch_rate(ep) for ep in episodes]
        rates = [r for r in rates if not math.isnan(r)]
        metrics["option_length"] = lengths.mean().item() if len(lengths) else float("nan")
        metrics["switch_rate"] = sum(rates) / len(rates) if rates else float("nan")
    return metrics


@torch.no_grad()
def evaluate(policy, env: EnvBase, episodes: int, max_episode_steps: int) -> dict[str, float]:
    """Runs at least ``episodes`` deterministic episodes and returns their metrics.

    Args:
        policy: the acting policy (e.g. ``HASAgent.policy``).
        env: the evaluation env (batched envs give one episode per env per rollout).
        episodes: number of episodes to evaluate (the paper: 20).
        max_episode_steps: the env's time limit, so every rollout holds whole episodes.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    collected: list[TensorDictBase] = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        while len(collected) < episodes:
            rollout = env.rollout(max_episode_steps, policy, break_when_any_done=False)
            ended = first_episodes(rollout)
            if not ended:
                # no episode ended within the rollout: more rollouts would not end one either
                raise ValueError(f"no episode ended within max_episode_steps={max_episode_steps}: "
                                 "give the env's time limit")
            collected.extend(ended)
    return episode_metrics(collected[:episodes])
