"""A replay storage that stores every key of a transition and reads back only some.

A HAS transition carries about 40 keys (the scheduler's state, the policy's outputs, the
goals, ...); a learner reads about ten of them. ``LazyTensorStorage`` gathers every key of
every sampled row, which made sampling the low-level buffer cost about a millisecond per
batch of 256 here; gathering only the keys the learners read took a fifth of that.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import is_tensor_collection
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage


class KeySelectingStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose reads return only ``read_keys``; it stores all keys.

    Every read goes through :meth:`get` (``ReplayBuffer.sample`` and indexing a buffer,
    ``rb[i]``, alike), so a sampled batch holds ``read_keys`` only (keys not stored are
    skipped), while the storage itself, its checkpoints (``state_dict``) and what is
    written stay whole. ``read_keys=None`` reads everything, as ``LazyTensorStorage``.

    Args:
        max_size: capacity, as for ``LazyTensorStorage``.
        read_keys: the keys to read back.
        **kwargs: passed to ``LazyTensorStorage``.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=KeySelectingStorage(10, read_keys=["a"]), batch_size=2)
        >>> _ = rb.extend(TensorDict({"a": torch.zeros(4), "b": torch.ones(4)}, [4]))
        >>> sorted(rb.sample().keys())  # the buffer's own "index" is added by the buffer
        ['a', 'index']
    """

    def __init__(self, max_size: int, *, read_keys: Sequence[NestedKey] | None = None, **kwargs) -> None:
        super().__init__(max_size, **kwargs)
        self.read_keys = None if read_keys is None else list(dict.fromkeys(read_keys))

    def get(self, index):
        keys = self.read_keys
        if keys is None or not self.initialized or not is_tensor_collection(self._storage):
            return super().get(index)
        if isinstance(index, torch.Tensor) and index.dtype == torch.long and index.numel() and _within(index, len(self)):
            # the sampler's indices, all below len(self): gather from the storage as it is,
            # which skips the [:len] slice of every key that LazyTensorStorage.get makes
            return self._storage.select(*keys, strict=False)[index]
        out = super().get(index)
        return out.select(*keys, strict=False) if is_tensor_collection(out) else out


def _within(index: torch.Tensor, length: int) -> bool:
    low, high = torch.aminmax(index)
    return bool(low >= 0) and bool(high < length)
