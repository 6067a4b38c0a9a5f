"""Collection in one process or across worker processes, with TorchRL's collectors.

A run collects with one of TorchRL's collectors (``collector.kind`` of the recipe):

==============  ===================================================================
``single``      ``Collector``: the env steps in the training process (the default)
``multi_sync``  ``MultiSyncCollector``: ``workers`` processes each step their env(s);
                a batch holds every worker's share, stacked (``[workers * B, T]``)
``multi_async`` ``MultiAsyncCollector``: each batch is one worker's, and the workers go
                on stepping while the learners update
==============  ===================================================================

Nothing in the acting policy or the scheduler changes between them: the option state
lives in each env's tensordict (:class:`~torchrl_has.transforms.OptionScheduler`), so a
worker's env carries its own. Each worker's env is tagged with its index
(:func:`tag_worker`, a ``TensorDictPrimer``), which lets
:class:`~torchrl_has.data.TransitionBuilder` keep the steps of each worker apart when
batches of different workers interleave.

Workers act with weights the training process sends them after its updates
(``update_policy_weights_()``, TorchRL's ``SharedMemWeightSyncScheme(atomic=True)``): the
parameters and the buffers of the whole acting policy, so the observation statistics and
the termination's training step (the incentive's schedule) travel with the networks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.data import Unbounded
from torchrl.envs import EnvBase, TensorDictPrimer
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_has import _keys

COLLECTOR_KINDS = ("single", "multi_sync", "multi_async")


def worker_seeds(seed: int, workers: int) -> list[int]:
    """One env seed per worker, from independent streams of ``seed`` (numpy's
    ``SeedSequence``): unlike ``seed + i``, worker 1 of seed 0 is not worker 0 of seed 1.

    Example:
        >>> worker_seeds(0, 2) == worker_seeds(0, 2)
        True
        >>> len(set(worker_seeds(0, 3) + worker_seeds(1, 3)))
        6
    """
    children = np.random.SeedSequence(int(seed)).spawn(int(workers))
    return [int(child.generate_state(1)[0]) for child in children]


def tag_worker(env: EnvBase, index: int) -> EnvBase:
    """Appends a ``TensorDictPrimer`` writing ``"worker"`` = ``index`` at every step."""
    env.append_transform(
        TensorDictPrimer(
            {_keys.WORKER: Unbounded(shape=(1,), dtype=torch.int64)},
            default_value=int(index),
            expand_specs=True,
        )
    )
    return env


class _WorkerEnv:
    """A picklable env factory for worker ``index``, called in the worker process."""

    def __init__(self, make_env: Callable[..., EnvBase], seed: int, index: int) -> None:
        self.make_env, self.seed, self.index = make_env, seed, index

    def __call__(self) -> EnvBase:
        # the worker's own torch generator draws the policy's samples there: seed it too,
        # or a spawned worker starts from a random state and seeded runs differ
        torch.manual_seed(self.seed)
        return tag_worker(self.make_env(seed=self.seed), self.index)


def make_collector(
    kind: str,
    make_env: Callable[..., EnvBase],
    policy,
    *,
    frames_per_batch: int,
    seed: int,
    workers: int = 1,
    env: EnvBase | None = None,
):
    """A TorchRL collector of ``kind`` (:data:`COLLECTOR_KINDS`) that runs forever
    (``total_frames=-1``; the training loop counts).

    Args:
        make_env: ``make_env(seed=...)`` builds one worker's env (picklable for the
            multi-process kinds: a module-level function or a ``functools.partial``).
        policy: the acting policy (its weights are sent to the workers).
        frames_per_batch: env steps per batch: all workers together for ``multi_sync``,
            one worker's for ``multi_async``, the env's for ``single``.
        seed: the run's seed; worker i's env is seeded with ``worker_seeds(seed)[i]``.
        workers: worker processes (``single``: 1).
        env: ``single`` only: step this env instead of building one (its seed is the
            caller's).
    """
    if kind not in COLLECTOR_KINDS:
        raise ValueError(f"collector kind must be one of {COLLECTOR_KINDS}, got {kind!r}")
    if kind == "single":
        if workers != 1:
            raise ValueError(f"the single collector has one worker, got workers={workers}")
        return Collector(env if env is not None else make_env(seed=seed), policy,
                         frames_per_batch=frames_per_batch, total_frames=-1)
    factories = [_WorkerEnv(make_env, s, i) for i, s in enumerate(worker_seeds(seed, workers))]
    common = dict(
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )
    if kind == "multi_sync":
        return MultiSyncCollector(factories, policy, cat_results="stack", **common)
    return MultiAsyncCollector(factories, policy, **common)


def as_rows(batch):
    """A collector batch as ``[rows, T]``: ``multi_sync`` stacks workers in front of the
    env batch (``[W, B, T]``)."""
    return batch.reshape(-1, batch.shape[-1]) if batch.ndim > 2 else batch
