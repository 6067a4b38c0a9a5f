"""Maximum-likelihood training of the discriminator q_psi(o|s') (paper Sec. 3.1, Eq. 3)."""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from torchrl_has.modules.discriminator import OptionDiscriminator


class DiscriminatorLoss(LossModule):
    """loss_discriminator = -E[log q_psi(o_t | s_{t+1})] over low-level transitions.

    Its output also holds the detached mean log-likelihood, ``discriminator_log_prob``, and
    the mean intrinsic reward it implies, ``intrinsic_reward`` (Eq. 3).

    Example:
        >>> import torch
        >>> loss = DiscriminatorLoss(OptionDiscriminator(2, 3))
        >>> td = TensorDict({"option": torch.rand(4, 3), "next": {"state": torch.randn(4, 2)}}, [4])
        >>> loss(td)["loss_discriminator"].shape
        torch.Size([])
    """

    def __init__(self, discriminator: OptionDiscriminator) -> None:
        super().__init__()
        self.discriminator = discriminator

    @property
    def in_keys(self):
        return self.discriminator.in_keys

    def set_keys(self, **kwargs) -> None:
        """Renames the discriminator's keys (``state``, ``next_state``, ``action``, ``option``)."""
        self.discriminator.set_keys(**kwargs)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        log_prob = self.discriminator.log_prob(tensordict)
        mean = log_prob.mean()
        return TensorDict(
            {
                "loss_discriminator": -mean,
                "discriminator_log_prob": mean.detach(),
                "intrinsic_reward": mean.detach() - self.discriminator.log_prior(),
            },
            batch_size=[],
        )
