"""Collection in one process or across worker processes, with TorchRL's collectors.

A run collects with one of TorchRL's collectors (``collector.kind`` of the recipe):

==============  ===================================================================
``single``      ``Collector``: the env steps in the training process (the default)
``multi_sync``  ``MultiSyncCollector``: ``workers`` processes each step their env(s);
                a batch holds every worker's share, stacked (``[workers * B, T]``)
``multi_async`` ``MultiAsyncCollector``: each batch is one worker's, and the workers go
                on stepping while the learners update
``ray``         ``torchrl.collectors.distributed.RayCollector``: as ``multi_async``, with
                each worker a Ray actor (one CPU) on a Ray cluster: a local one started
                for the run, or the cluster at ``ray_address`` (``"auto"``: the one this
                machine belongs to), whose actors may run on other machines
==============  ===================================================================

Nothing in the acting policy or the scheduler changes between them: the option state
lives in each env's tensordict (:class:`~torchrl_has.transforms.OptionScheduler`), so a
worker's env carries its own. Each worker's env is tagged with its index
(:func:`tag_worker`, a ``TensorDictPrimer``), which lets
:class:`~torchrl_has.data.TransitionBuilder` keep the steps of each worker apart when
batches of different workers interleave.

Workers act with weights the training process sends them after its updates
(``update_policy_weights_()``, TorchRL's ``SharedMemWeightSyncScheme(atomic=True)``; for
Ray, :class:`RayPolicyWeights` through Ray's object store): the parameters and the buffers
of the whole acting policy, so the observation statistics and the termination's training
step (the incentive's schedule) travel with the networks.

Each of Ray's remote collectors numbers its trajectories from 0, so the ``ray`` kind
rewrites ``("collector", "traj_ids")`` to ``traj_id * workers + worker``
(:class:`GlobalTrajIds`): hindsight relabelling groups rows into episodes by that id.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.collectors.weight_update import WeightUpdaterBase
from torchrl.data import Unbounded
from torchrl.envs import EnvBase, TensorDictPrimer
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_has import _keys

COLLECTOR_KINDS = ("single", "multi_sync", "multi_async", "ray")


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


class GlobalTrajIds:
    """A collector ``postproc``: makes trajectory ids unique across workers whose
    collectors each count from 0, as ``traj_id * workers + worker``.

    Example:
        >>> from tensordict import TensorDict
        >>> batch = TensorDict({"worker": torch.tensor([[1], [1]]),
        ...                     ("collector", "traj_ids"): torch.tensor([0, 2])}, [2])
        >>> GlobalTrajIds(3)(batch)["collector", "traj_ids"].tolist()
        [1, 7]
    """

    def __init__(self, workers: int) -> None:
        self.workers = int(workers)

    def __call__(self, batch):
        traj = batch.get(_keys.TRAJ_IDS)
        worker = batch.get(_keys.WORKER).reshape(traj.shape)
        batch.set(_keys.TRAJ_IDS, traj * self.workers + worker)
        return batch


class RayPolicyWeights(WeightUpdaterBase):
    """Sends the acting policy's weights to a ``RayCollector``'s remote collectors.

    The weights (parameters and buffers, :meth:`TensorDict.from_module`) are copied into
    Ray's object store once per update and applied by each remote collector's
    ``update_policy_weights_``. The call is not waited for: Ray runs one caller's calls
    to an actor in the order they were made, so the update lands before the next batch
    that worker is asked for, and a worker that is mid-batch does not hold up the
    learner (the training loop syncs every worker after each of its updates). An error
    of an earlier update is raised at the next one.

    TorchRL's default for ``RayCollector``, ``RayWeightSyncScheme``, sets up a Gloo
    process group between the learner and the actors; on this project's machine its
    first ``update_policy_weights_`` timed out (``DistStoreError`` after 60 s).

    Args:
        policy: the learner's acting policy (its weights are read at each update).
    """

    def __init__(self, policy: torch.nn.Module) -> None:
        super().__init__()
        self.weights = TensorDict.from_module(policy).data
        self._pending: dict[int, object] = {}

    def all_worker_ids(self) -> list[int]:
        return list(range(len(self.collector.remote_collectors)))

    def _get_server_weights(self):
        import ray

        self._raise_failed()
        return ray.put(self.weights.clone())

    def _maybe_map_weights(self, server_weights):
        return server_weights

    def _skip_update(self, worker_id: int) -> bool:
        return False

    def _sync_weights_with_worker(self, worker_id: int, server_weights) -> None:
        remote = self.collector.remote_collectors[worker_id]
        self._pending[worker_id] = remote.update_policy_weights_.remote(server_weights)

    def _raise_failed(self) -> None:
        import ray

        refs = list(self._pending.values())
        if refs:
            done, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
            for ref in done:
                ray.get(ref)  # raises the remote error, if any


def make_collector(
    kind: str,
    make_env: Callable[..., EnvBase],
    policy,
    *,
    frames_per_batch: int,
    seed: int,
    workers: int = 1,
    env: EnvBase | None = None,
    ray_address: str | None = None,
):
    """A TorchRL collector of ``kind`` (:data:`COLLECTOR_KINDS`) that runs until the
    training loop stops it (``total_frames=-1``; Ray's: as many as an int holds).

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
        ray_address: ``ray`` only: the Ray cluster to join (``"auto"``: this machine's;
            ``None``: start a local one with a CPU per worker for the run, or use the
            one this process is already connected to).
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
    if kind == "ray":
        return _ray_collector(factories, policy, frames_per_batch, ray_address)
    return MultiAsyncCollector(factories, policy, **common)


def ray_workers_at_full_priority() -> None:
    """Makes a local Ray started after this call run its workers at nice 0.

    Ray starts them at nice 15 unless told otherwise (``RAY_worker_niceness``): runs and
    actors then yield the cores to every other process (measured here: 4 frames/s against
    80 beside two other runs). A cluster started with ``ray start`` takes its own setting.
    """
    os.environ.setdefault("RAY_worker_niceness", "0")


def _ray_collector(factories, policy, frames_per_batch: int, address: str | None):
    from torchrl.collectors.distributed import RayCollector

    workers = len(factories)
    init = {"address": address, "include_dashboard": False}
    if address is None:
        # Ray's CPUs are logical: one per worker, so each actor is scheduled even where
        # the machine has fewer cores than workers
        init["num_cpus"] = max(workers, os.cpu_count() or 1)
        ray_workers_at_full_priority()
    return RayCollector(
        factories,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=sys.maxsize,  # RayCollector stops at total_frames; -1 would stop at once
        collector_class=Collector,
        sync=False,
        ray_init_config=init,
        remote_configs={"num_cpus": 1, "num_gpus": 0},
        weight_updater=RayPolicyWeights(policy),
        postproc=GlobalTrajIds(workers),
    )


def as_rows(batch):
    """A collector batch as ``[rows, T]``: ``multi_sync`` stacks workers in front of the
    env batch (``[W, B, T]``)."""
    return batch.reshape(-1, batch.shape[-1]) if batch.ndim > 2 else batch
