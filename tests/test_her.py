"""Hindsight relabelling: exact rewards, goals from later steps of the same episode only,
no episode crossing (batched envs, buffer wrap-around), option bookkeeping untouched."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage

from torchrl_has import _keys
from torchrl_has.agents.has import HASAgent, HASConfig
from torchrl_has.data import GoalRelabelBuffer, TransitionBuilder, her_ratio
from torchrl_has.envs import GoalReward, goal_reward, make_env
from torchrl_has.train import TrainConfig
from torchrl_has.transforms import OptionScheduler
from torchrl_has.settings import replace_settings

K = 3
# what relabelling may change; everything else of a row must stay as stored
RELABELLED = {
    _keys.DESIRED_GOAL, ("next", _keys.DESIRED_GOAL), _keys.OBSERVATION,
    ("next", _keys.OBSERVATION), ("next", _keys.REWARD), ("next", _keys.TERMINATED),
    ("next", _keys.DONE), ("next", _keys.OPTION_END), "relabelled",
}


def _toy_batches(num_envs: int = 3, batches: int = 10, frames_per_batch: int = 30, seed: int = 0,
                 max_episode_steps: int | None = None):
    """Collector batches of an untrained HAS agent on the toy with a random goal per episode.

    10 steps per env per batch: episodes (up to 30 steps) span batches.
    """
    torch.manual_seed(seed)
    env = make_env("PointMass", num_envs=num_envs, seed=seed, random_goal=True,
                   max_episode_steps=max_episode_steps)
    env.append_transform(OptionScheduler(3, K))
    # motion skills: this env's scheduler carries no option origin for anchored ones
    agent = HASAgent(replace_settings(HASConfig(), {"scheduler.option_dim": 3, "scheduler.k": K, "network.hidden": (16,), "discriminator.input": "state_difference"}),
                     obs_dim=4, state_dim=2,
                     action_spec=env.full_action_spec[_keys.ACTION], segment_goals=True)
    collector = Collector(env, agent.policy, frames_per_batch=frames_per_batch,
                          total_frames=frames_per_batch * batches)
    raw = [b.clone() for b in collector]
    collector.shutdown()
    return raw


@pytest.fixture(scope="module")
def toy():
    raw = _toy_batches()
    builder = TransitionBuilder(K, segment_goals=True)
    lows, highs = zip(*(builder(b) for b in raw))
    steps = torch.cat([b.reshape(-1) for b in raw])
    return {"raw": raw, "steps": steps, "low": torch.cat(lows), "high": torch.cat(highs)}


def _buffer(data, *, segment: bool, ratio: float = 1.0, capacity: int = 10_000, drop_cut: bool = False):
    rb = GoalRelabelBuffer(GoalReward("PointMass"), her_ratio=ratio, segment=segment, drop_cut=drop_cut,
                           storage=LazyTensorStorage(capacity), batch_size=128)
    for chunk in data.split(37):  # arrives in pieces that cut episodes, as from a collector
        rb.extend(chunk)
    return rb


def _episode(steps, traj):
    """The env steps of one trajectory, in time order."""
    rows = steps[steps.get(_keys.TRAJ_IDS) == traj]
    return rows[rows.get(_keys.STEP_COUNT).reshape(-1).argsort()]


def _source_step(episode, goal) -> int:
    """The step t' whose next achieved goal is ``goal`` (positions are continuous: unique)."""
    hits = (episode.get(("next", _keys.ACHIEVED_GOAL)) == goal).all(-1).nonzero().reshape(-1)
    assert len(hits), f"goal {goal.tolist()} was achieved nowhere in this episode"
    return int(episode.get(_keys.STEP_COUNT).reshape(-1)[hits[0]])


def _check_untouched(rb, batch, info):
    stored = rb.storage.get(info["index"])
    for key in stored.keys(True, True):
        if key not in RELABELLED and key != "index":
            assert torch.equal(batch.get(key), stored.get(key)), key


def test_step_rewards_equal_compute_reward_and_goals_come_from_later_steps(toy):
    rb = _buffer(toy["low"], segment=False)
    batch, info = rb.sample(return_info=True)
    assert info["relabelled"].all()
    for row in batch:
        episode = _episode(toy["steps"], row.get(_keys.TRAJ_IDS))
        goal = row.get(_keys.DESIRED_GOAL)
        t = int(row.get(_keys.STEP_COUNT))
        assert _source_step(episode, goal) >= t  # ag_{t'+1}, t' >= t: achieved after s_t
        expected = goal_reward(row.get(("next", _keys.ACHIEVED_GOAL)), goal, "PointMass")
        assert torch.equal(row.get(("next", _keys.REWARD)), expected)
        # the toy ends an episode on success: so does the relabelled transition
        assert bool(row.get(("next", _keys.TERMINATED))) == bool(expected == 0)
        for prefix in ((), ("next",)):
            obs = row.get(prefix + (_keys.OBSERVATION,))
            assert torch.equal(obs[-2:], goal)
            assert torch.equal(obs[:2], row.get(prefix + (_keys.STATE,)))
    _check_untouched(rb, batch, info)


def test_segment_rewards_are_recomputed_over_the_segment_steps(toy):
    rb = _buffer(toy["high"], segment=True)
    batch, info = rb.sample(return_info=True)
    for row in batch:
        episode = _episode(toy["steps"], row.get(_keys.TRAJ_IDS))
        goal = row.get(_keys.DESIRED_GOAL)
        t = int(row.get(_keys.STEP_COUNT))
        length = int(row.get(_keys.SEGMENT_LENGTH))
        assert _source_step(episode, goal) >= t
        # R_t from the raw env steps t .. t+L-1, stopping where the new goal is reached
        counts = episode.get(_keys.STEP_COUNT).reshape(-1)
        segment = episode[(counts >= t) & (counts < t + length)]
        assert segment.shape[0] == length
        rewards = goal_reward(segment.get(("next", _keys.ACHIEVED_GOAL)), goal, "PointMass")
        expected, reached = torch.zeros(1), False
        for r in rewards:
            expected = expected + r
            if r == 0:
                reached = True
                break
        assert torch.allclose(row.get(("next", _keys.REWARD)), expected, atol=1e-6)
        assert bool(row.get(("next", _keys.TERMINATED))) == reached
        assert torch.equal(row.get(("next", _keys.OBSERVATION))[-2:], goal)
    # options, switch, beta, segment length, decision flags: as stored
    _check_untouched(rb, batch, info)


def test_relabelling_with_the_stored_goal_gives_the_stored_rewards(toy):
    for data, segment in ((toy["low"], False), (toy["high"], True)):
        rb = _buffer(data, segment=segment)
        same = rb.relabel(data, data.get(_keys.DESIRED_GOAL))
        for key in (("next", _keys.REWARD), ("next", _keys.TERMINATED), ("next", _keys.DONE),
                    _keys.OBSERVATION, ("next", _keys.OBSERVATION)):
            assert torch.equal(same.get(key), data.get(key)), (segment, key)


def test_batched_episodes_are_stored_whole_and_in_order(toy):
    rb = _buffer(toy["low"], segment=False)
    stored = rb.storage[: len(rb)]
    traj = stored.get(_keys.TRAJ_IDS)
    done = stored.get(("next", _keys.DONE)).reshape(-1)
    # each trajectory is one contiguous run of rows in time order, ending with its done
    starts = torch.cat([torch.tensor([True]), traj[1:] != traj[:-1]])
    assert len(torch.unique(traj)) == int(starts.sum())
    ends = torch.cat([starts[1:], torch.tensor([True])])
    assert torch.equal(done, ends)
    counts = stored.get(_keys.STEP_COUNT).reshape(-1)
    assert ((counts[1:] == counts[:-1] + 1) | starts[1:]).all()
    # rows of the episodes still running are held back, not lost
    assert len(rb) + rb.pending == toy["low"].numel()


def test_goals_never_cross_an_episode_when_the_buffer_wraps(toy):
    rb = _buffer(toy["low"], segment=False, capacity=70)
    assert len(rb) == 70  # wrapped
    for _ in range(5):
        batch = rb.sample()
        for row in batch:
            episode = _episode(toy["steps"], row.get(_keys.TRAJ_IDS))
            assert _source_step(episode, row.get(_keys.DESIRED_GOAL)) >= int(row.get(_keys.STEP_COUNT))


def test_a_full_buffer_samples_after_every_write(toy):
    """TorchRL's episode cache compared the storage's cursor, a tensor once the storage has
    wrapped: the first sample after a write to a full buffer raised. The cache must also
    follow the new rows."""
    chunks = toy["low"].split(37)
    rb = _buffer(torch.cat(chunks[:3]), segment=False, capacity=70)
    assert len(rb) == 70
    for chunk in chunks[3:]:
        rb.extend(chunk)
        batch = rb.sample()
        for row in batch:
            episode = _episode(toy["steps"], row.get(_keys.TRAJ_IDS))
            assert _source_step(episode, row.get(_keys.DESIRED_GOAL)) >= int(row.get(_keys.STEP_COUNT))


def test_the_ratio_sets_the_share_of_relabelled_rows(toy):
    rb = _buffer(toy["low"], segment=False, ratio=0.25)
    _, info = rb.sample(return_info=True)
    assert int(info["relabelled"].sum()) == int(128 * 0.25)
    assert her_ratio() == 0.8
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        her_ratio(1.5)


def test_low_level_relabelling_ends_the_option_where_the_new_goal_ends_the_episode(toy):
    rb = _buffer(toy["low"], segment=False)
    batch, info = rb.sample(return_info=True)
    stored = rb.storage.get(info["index"])
    terminated = batch.get(("next", _keys.TERMINATED))
    expected = stored.get(("next", _keys.OPTION_END)) | terminated
    assert torch.equal(batch.get(("next", _keys.OPTION_END)), expected)


def test_held_rows_survive_a_checkpoint_and_can_be_discarded(toy):
    rb = _buffer(toy["low"], segment=False)
    assert rb.pending > 0
    copy = GoalRelabelBuffer(GoalReward("PointMass"), storage=LazyTensorStorage(10_000), batch_size=8)
    copy.load_state_dict(rb.state_dict())
    assert copy.pending == rb.pending and len(copy) == len(rb)
    assert copy.discard_unfinished() == rb.pending and copy.pending == 0


def test_high_level_data_without_segment_goals_is_refused(toy):
    rb = _buffer(toy["high"].exclude(_keys.SEGMENT_ACHIEVED_GOAL), segment=True)
    with pytest.raises(KeyError, match="segment_goals=True"):
        rb.sample()


def test_an_observation_without_the_goal_at_its_end_is_refused(toy):
    low = toy["low"].clone()
    low.set(_keys.OBSERVATION, low.get(_keys.OBSERVATION).flip(-1))
    rb = _buffer(low, segment=False)
    with pytest.raises(ValueError, match="does not end with"):
        rb.sample()


def test_dropped_cut_segments_end_their_episodes_and_are_not_stored():
    # a 31-step limit at k = 3: an episode that runs to it ends in a 1-step cut segment
    raw = _toy_batches(batches=12, max_episode_steps=31)
    builder = TransitionBuilder(K, segment_goals=True, cut_segments="mark")
    marked = torch.cat([builder(b)[1] for b in raw])
    cut = marked.get(("next", _keys.SEGMENT_CUT)).reshape(-1)
    assert cut.any()
    rb = _buffer(marked, segment=True, drop_cut=True)
    stored = rb.storage[: len(rb)]
    assert _keys.SEGMENT_CUT not in stored.get("next").keys()
    short = stored.get(_keys.SEGMENT_LENGTH).reshape(-1) < K
    assert stored.get(("next", _keys.TERMINATED)).reshape(-1)[short].all()  # only a termination's
    # every row but the cut ones is stored or still held for its episode's end
    assert len(rb) + rb.pending == int((~cut).sum())
    assert int(marked[cut].get(_keys.SEGMENT_LENGTH).max()) < K
    traj = stored.get(_keys.TRAJ_IDS)
    end = stored.get(("next", "episode_end")).reshape(-1)
    # each episode's last stored row, and only it, is marked as its end
    last = torch.cat([traj[1:] != traj[:-1], torch.tensor([True])])
    assert torch.equal(end, last)
    ended_by_cut = torch.isin(traj, marked[cut].get(_keys.TRAJ_IDS))
    assert not stored.get(("next", _keys.DONE)).reshape(-1)[ended_by_cut & end].any()  # bootstrapped
    steps = torch.cat([b.reshape(-1) for b in raw])
    batch, info = rb.sample(return_info=True)
    for row in batch[info["relabelled"]]:
        episode = _episode(steps, row.get(_keys.TRAJ_IDS))
        assert _source_step(episode, row.get(_keys.DESIRED_GOAL)) >= int(row.get(_keys.STEP_COUNT))
    _check_untouched(rb, batch, info)


def test_marked_rows_and_drop_cut_go_together(toy):
    marked = torch.cat([TransitionBuilder(K, segment_goals=True, cut_segments="mark")(b)[1]
                        for b in toy["raw"]])
    with pytest.raises(ValueError, match="need GoalRelabelBuffer\\(drop_cut=True\\)"):
        _buffer(marked, segment=True)
    with pytest.raises(ValueError, match="drop_cut=True needs rows"):
        _buffer(toy["high"], segment=True, drop_cut=True)


def test_no_rows_held_counts_zero(toy):
    rb = _buffer(toy["low"][:0], segment=False)
    rb.extend(toy["low"][:0])
    assert rb.pending == 0


def test_segment_goals_are_the_achieved_goals_after_each_segment_step(toy):
    high = toy["high"]
    achieved = high.get(_keys.SEGMENT_ACHIEVED_GOAL)
    assert achieved.shape[-2:] == (K, 2)
    last = achieved[torch.arange(len(high)), high.get(_keys.SEGMENT_LENGTH).reshape(-1) - 1]
    assert torch.equal(last, high.get(("next", _keys.ACHIEVED_GOAL)))


@pytest.mark.parametrize("task", ["FetchReach", "FetchPush"])
def test_goal_reward_reproduces_the_fetch_rewards_bit_for_bit(task):
    env = make_env(task, seed=0)
    try:
        torch.manual_seed(0)
        td = env.rollout(60, break_when_any_done=False)  # crosses an episode end
    finally:
        env.close()
    reward = GoalReward(task)(td.get(("next", _keys.ACHIEVED_GOAL)), td.get(("next", _keys.DESIRED_GOAL)))
    assert torch.equal(reward, td.get(("next", _keys.REWARD)))
    assert not GoalReward(task).terminates_on_success


def test_her_config_errors_name_the_setting():
    with pytest.raises(ValueError, match="action_repeat"):
        replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "action_repeat": 3, "her.enabled": True}).validate()
    with pytest.raises(ValueError, match="her.strategy"):
        replace_settings(TrainConfig(), {"env.task": "PointMass", "her.enabled": True, "her.strategy": "past"}).validate()
    with pytest.raises(ValueError, match=r"her.ratio must be in \[0, 1\]"):
        replace_settings(TrainConfig(), {"env.task": "PointMass", "her.enabled": True, "her.ratio": 1.5}).validate()
