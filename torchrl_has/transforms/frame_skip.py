"""Action repeat that stops where the episode ends (SACR's frame skip)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import FrameSkipTransform

REPEATS = "repeats"


class EpisodeFrameSkip(FrameSkipTransform):
    """TorchRL's ``FrameSkipTransform``, but an action is repeated only while its episode runs.

    ``FrameSkipTransform`` steps the env ``frame_skip`` times whatever the done flags say:
    an action repeated across the time limit runs the env past it (Fetch's 50-step episode
    becomes 51 env steps with ``frame_skip=3``, and success is read at the 51st), and one
    repeated across a termination steps a finished episode. Here an env whose episode ended
    during the repeat keeps that step's next state and flags, and its reward sums only the
    steps it took, as HAS's last option segment does when the limit cuts it short.

    ``("next", "repeats")`` is the number of env steps each agent step took: ``frame_skip``,
    fewer at an episode's end. Envs of a batch are stepped together; one that is done is
    stepped with the others, but what that step returns for it is discarded.

    Args:
        frame_skip: env steps per agent step, >= 1.
    """

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        parent = self.parent
        if parent is None:
            raise RuntimeError("parent not found for EpisodeFrameSkip")
        reward_key = parent.reward_key
        done_key = next(k for k in parent.done_keys if (k if isinstance(k, str) else k[-1]) == "done")
        reward = next_tensordict.get(reward_key)
        done = next_tensordict.get(done_key).clone()
        repeats = torch.ones_like(done, dtype=torch.long)
        for _ in range(self.frame_skip - 1):
            if done.all():
                break
            step = parent._step(tensordict)
            running = ~done
            reward = reward + step.get(reward_key) * running.to(reward.dtype)
            repeats = repeats + running.to(repeats.dtype)
            # an unbatched env gets here only while running; a batch keeps its done envs' rows
            next_tensordict = next_tensordict.where(done.reshape(step.batch_size), step) if step.batch_size else step
            done = done | next_tensordict.get(done_key)
        next_tensordict.set(reward_key, reward)
        next_tensordict.set(REPEATS, repeats)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        done_spec = self.parent.full_done_spec[self.parent.done_keys[0]]
        observation_spec[REPEATS] = Unbounded(done_spec.shape, dtype=torch.long, device=observation_spec.device)
        return observation_spec

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        done_spec = self.parent.full_done_spec[self.parent.done_keys[0]]
        tensordict_reset.set(REPEATS, torch.zeros(done_spec.shape, dtype=torch.long,
                                                  device=tensordict_reset.device))
        return tensordict_reset
