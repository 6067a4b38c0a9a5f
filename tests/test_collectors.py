"""Collection across worker processes: TorchRL's multi-process collectors under HAS."""

from __future__ import annotations

import functools

import pytest
import torch
from tensordict.nn import TensorDictSequential

from torchrl_has import _keys
from torchrl_has.collectors import (
    GlobalTrajIds,
    as_rows,
    make_collector,
    ray_workers_at_full_priority,
    tag_worker,
    worker_seeds,
)
from torchrl_has.agents.has import HASConfig, SchedulerConfig
from torchrl_has.envs import make_env
from torchrl_has.settings import ConfigError, replace_settings
from torchrl_has.train import NetworkConfig, Trainer, TrainConfig, make_agent, make_has_env

# the paper's small incentive keeps beta_eta inside (0, 1), so a step the workers miss shows in it
SCHEDULER = SchedulerConfig(option_dim=2, k=3, eta=0.1, incentive_sign=-1)
AGENT = HASConfig(scheduler=SCHEDULER, network=NetworkConfig(hidden=(16,)), total_steps=1000)
TINY = replace_settings(TrainConfig(scheduler=SCHEDULER, network=NetworkConfig(hidden=(16,))), {
    "env.task": "PointMass", "collector.total_frames": 120, "collector.frames_per_batch": 20,
    "collector.warmup_frames": 40, "replay_buffer.batch_size": 8, "replay_buffer.size": 1000,
    "eval.interval": 100, "eval.episodes": 1, "checkpoint.interval": 0})


def test_worker_seeds_are_fixed_and_apart_across_runs():
    assert worker_seeds(0, 3) == worker_seeds(0, 3)
    seeds = worker_seeds(0, 3) + worker_seeds(1, 3)
    assert len(set(seeds)) == 6
    assert all(0 <= s < 2**32 for s in seeds)


def test_tag_worker_marks_every_step():
    env = tag_worker(make_env("PointMass", num_envs=2, seed=0), 5)
    td = env.rollout(30, break_when_any_done=False)
    assert td["next", "done"].any()  # across an episode end too
    assert (td[_keys.WORKER] == 5).all()


def test_bad_collector_settings_are_refused_by_name():
    with pytest.raises(ConfigError, match="collector.kind must be one of"):
        replace_settings(TINY, {"collector.kind": "ray_cluster"}).validate()
    with pytest.raises(ConfigError, match="collector.workers must be 1 with collector.kind='single'"):
        replace_settings(TINY, {"collector.workers": 2}).validate()
    with pytest.raises(ConfigError, match="collector.workers must be a number that, times env.num_envs, divides"):
        replace_settings(TINY, {"collector.kind": "multi_sync", "collector.workers": 3}).validate()
    with pytest.raises(ConfigError, match="collector.ray_address must be null unless collector.kind='ray'"):
        replace_settings(TINY, {"collector.ray_address": "auto"}).validate()
    replace_settings(TINY, {"collector.kind": "ray", "collector.workers": 2, "collector.ray_address": "auto"}).validate()


def test_global_trajectory_ids_are_unique_across_workers_that_count_from_zero():
    from tensordict import TensorDict

    # two workers of three, each with trajectories 0 and 1 of its own
    batch = TensorDict({_keys.WORKER: torch.tensor([[0], [0], [2], [2]]),
                        _keys.TRAJ_IDS: torch.tensor([0, 1, 0, 1])}, [4])
    ids = GlobalTrajIds(3)(batch.clone()).get(_keys.TRAJ_IDS)
    assert ids.tolist() == [0, 3, 2, 5]
    # a batch of [envs, T] rows keeps its shape
    rows = TensorDict({_keys.WORKER: torch.ones(2, 5, 1, dtype=torch.long),
                       _keys.TRAJ_IDS: torch.arange(10).reshape(2, 5)}, [2, 5])
    assert torch.equal(GlobalTrajIds(2)(rows).get(_keys.TRAJ_IDS), torch.arange(10).reshape(2, 5) * 2 + 1)


def _policy_outputs(agent, batch):
    """The acting policy's deterministic outputs, recomputed here on a batch's inputs:
    the standardised observation, the intra-option policy's loc and the decision's beta
    (from the batch's own o+, which the worker drew)."""
    td = batch.select(*[k for k in batch.keys() if k != "next"]).clone()
    seq = TensorDictSequential(*agent._norms())
    seq(td)
    agent.termination(td)
    # the batch's activated option, so the intra-option policy sees what the worker's did
    td.set(_keys.OPTION, batch.get(_keys.OPTION))
    agent.intra_policy(td)
    return td.get(_keys.OBSERVATION_NORM), td.get("loc"), td.get(_keys.BETA)


@pytest.mark.parametrize("sync", [True, False], ids=["synced", "control-not-synced"])
def test_workers_act_with_the_weights_norms_and_step_sent_to_them(sync):
    env = make_has_env("PointMass", AGENT, seed=0, num_envs=1)
    agent = make_agent(env, AGENT)
    collector = make_collector(
        "multi_sync", functools.partial(make_has_env, "PointMass", AGENT, num_envs=1),
        agent.policy, frames_per_batch=40, seed=0, workers=2,
    )
    try:
        batches = iter(collector)
        first = as_rows(next(batches))
        assert first.shape == (2, 20)
        assert sorted(first[_keys.WORKER][:, 0, 0].tolist()) == [0, 1]
        # change everything the workers must see: norms, the incentive's step, weights
        agent.observe(first)
        agent.set_training_step(123)  # the incentive's schedule: another shift of beta
        with torch.no_grad():
            for p in agent.policy.parameters():
                p.add_(0.05 * torch.randn_like(p))
        if sync:
            collector.update_policy_weights_()
        second = as_rows(next(batches))
        norm, loc, beta = _policy_outputs(agent, second)
        decided = second[_keys.IS_DECISION].squeeze(-1) & ~second[_keys.IS_INIT].squeeze(-1)
        assert decided.any()
        same = (
            torch.allclose(norm, second[_keys.OBSERVATION_NORM], atol=1e-6),
            torch.allclose(loc, second["loc"], atol=1e-5),
            torch.allclose(beta[decided], second[_keys.BETA][decided], atol=1e-5),
        )
        assert all(same) if sync else not any(same), same
    finally:
        collector.shutdown()
        env.close()


@pytest.mark.parametrize("kind", ["multi_sync", "multi_async"])
def test_training_with_worker_processes(kind):
    cfg = replace_settings(TINY, {"collector.kind": kind, "collector.workers": 2})
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
    finally:
        trainer.close()
    assert result["final"]["frames"] == 120
    assert trainer.n_updates["low"] > 0 and trainer.n_updates["high"] > 0
    # every env step gives one low-level transition, except the last kept per worker
    assert 120 - 2 <= len(trainer.buffers["low"]) <= 120
    assert len(trainer.buffers["high"]) > 0


def _check_a_two_worker_run_resumes(kind: str, run_dir) -> None:
    """60 env steps, a checkpoint, then a resume to 120."""
    cfg = replace_settings(TINY, {"collector.kind": kind, "collector.workers": 2, "collector.total_frames": 60})
    trainer = Trainer(cfg, run_dir)
    try:
        trainer.run()
        stored = len(trainer.buffers["low"])
        updates = dict(trainer.n_updates)
    finally:
        trainer.close()
    resumed = Trainer.resume(run_dir, total_frames=120)
    try:
        assert resumed.frames == 60 and len(resumed.buffers["low"]) == stored
        assert resumed.n_updates == updates
        result = resumed.run()
    finally:
        resumed.close()
    assert result["final"]["frames"] == 120
    # the restarted episodes cost at most the steps each worker kept
    assert 120 - 2 * 2 <= len(resumed.buffers["low"]) <= 120


@pytest.mark.parametrize("kind", ["multi_sync", "multi_async"])
def test_a_worker_run_resumes_from_its_checkpoint(kind, tmp_path):
    _check_a_two_worker_run_resumes(kind, tmp_path)


def test_a_seeded_multi_sync_run_collects_the_same_data_twice():
    cfg = replace_settings(TINY, {"collector.kind": "multi_sync", "collector.workers": 2, "collector.total_frames": 60})
    actions = []
    for _ in range(2):
        trainer = Trainer(cfg)
        try:
            trainer.run()
            actions.append(trainer.buffers["low"][:].get("action").clone())
        finally:
            trainer.close()
    assert actions[0].shape[0] >= 58
    assert torch.equal(actions[0], actions[1])


# --- Ray: a local cluster on the loopback address, started and shut down by the tests -------
@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray_workers_at_full_priority()
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False,
             log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.mark.parametrize("sync", [True, False], ids=["synced", "control-not-synced"])
def test_ray_workers_act_with_the_weights_norms_and_step_sent_to_them(local_ray, sync):
    env = make_has_env("PointMass", AGENT, seed=0, num_envs=1)
    agent = make_agent(env, AGENT)
    collector = make_collector(
        "ray", functools.partial(make_has_env, "PointMass", AGENT, num_envs=1),
        agent.policy, frames_per_batch=20, seed=0, workers=2,
    )
    try:
        batches = iter(collector)
        first = as_rows(next(batches))
        agent.observe(first)
        agent.set_training_step(123)
        with torch.no_grad():
            for p in agent.policy.parameters():
                p.add_(0.05 * torch.randn_like(p))
        if sync:
            collector.update_policy_weights_()
        # each worker's next request comes after the update; a batch already in flight
        # (the other worker's first one) was collected before it
        in_flight = {0, 1} - {int(first[_keys.WORKER].reshape(-1)[0])}
        checked, seen, traj_ids = 0, set(), {0: set(), 1: set()}
        # until both actors delivered batches asked for after the update (waiting, not a
        # time limit: how far apart the actors start depends on the machine's load)
        while checked < 3 or seen != {0, 1}:
            batch = as_rows(next(batches))
            worker = int(batch[_keys.WORKER].reshape(-1)[0])
            traj_ids[worker] |= set(batch[_keys.TRAJ_IDS].reshape(-1).tolist())
            if worker in in_flight:
                in_flight.discard(worker)
                continue
            norm, loc, _ = _policy_outputs(agent, batch)
            same = (torch.allclose(norm, batch[_keys.OBSERVATION_NORM], atol=1e-6),
                    torch.allclose(loc, batch["loc"], atol=1e-5))
            assert all(same) if sync else not any(same), (worker, same)
            checked += 1
            seen.add(worker)
        assert not traj_ids[0] & traj_ids[1]  # made unique across the actors (GlobalTrajIds)
    finally:
        collector.shutdown()
        env.close()
    assert local_ray.is_initialized()  # the collector used the cluster it found, and left it up


def test_training_with_ray_actors(local_ray):
    cfg = replace_settings(TINY, {"collector.kind": "ray", "collector.workers": 2})
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
        storage = trainer.buffers["low"].storage
        low = storage._storage[: len(storage)]  # every stored key (sampling reads fewer)
    finally:
        trainer.close()
    assert result["final"]["frames"] == 120
    assert trainer.n_updates["low"] > 0 and trainer.n_updates["high"] > 0
    assert 120 - 2 <= len(low) <= 120
    # which actors filled 6 asynchronous batches depends on how far apart they started
    # (under load one actor did all of them); both acting is the weights test's
    assert set(low[_keys.WORKER].reshape(-1).tolist()) <= {0, 1}
    # trajectory ids: one worker's never repeat another's
    traj, worker = low[_keys.TRAJ_IDS].reshape(-1), low[_keys.WORKER].reshape(-1)
    for t in traj.unique():
        assert worker[traj == t].unique().numel() == 1


def test_a_ray_run_resumes_from_its_checkpoint(local_ray, tmp_path):
    _check_a_two_worker_run_resumes("ray", tmp_path)
