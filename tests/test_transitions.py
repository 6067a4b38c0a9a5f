"""TransitionBuilder: low- and high-level transitions from collected env steps."""

from __future__ import annotations

import pytest
import torch

from torchrl_has.agents.has import HASConfig
from torchrl_has.data import TransitionBuilder, option_run_lengths, switch_rate
from torchrl_has.train import make_agent, make_has_env
from torchrl_has.settings import replace_settings

K = 3


@pytest.fixture(scope="module")
def rollout():
    config = replace_settings(HASConfig(), {"scheduler.option_dim": 2, "scheduler.k": K, "network.hidden": (16,)})
    env = make_has_env("PointMass", config, seed=1, num_envs=3)
    agent = make_agent(env, config)
    torch.manual_seed(1)
    td = env.rollout(61, agent.policy, break_when_any_done=False)
    # a row id that survives into the transitions: (env, time)
    b, t = torch.meshgrid(torch.arange(td.shape[0]), torch.arange(td.shape[1]), indexing="ij")
    td["row"] = torch.stack([b, t], -1)
    return td.exclude("loc", "scale")


def _build(td, sizes):
    builder = TransitionBuilder(K)
    lows, highs, start = [], [], 0
    for size in sizes:
        low, high = builder(td[:, start : start + size])
        lows.append(low)
        highs.append(high)
        start += size
    assert start == td.shape[1]
    return torch.cat(lows), torch.cat(highs)


def _sorted(td):
    key = td["row"][:, 0] * 10_000 + td["row"][:, 1]
    return td[key.argsort()]


def test_high_level_reward_is_the_segment_sum(rollout):
    _, high = _build(rollout, [rollout.shape[1]])
    reward = rollout["next", "reward"].squeeze(-1)
    for i in range(high.shape[0]):
        b, t = high["row"][i].tolist()
        n = int(high["segment_length"][i])
        assert 1 <= n <= K
        expected = reward[b, t : t + n].sum().item()
        assert high["next", "reward"][i].item() == pytest.approx(expected, abs=1e-6)


def test_high_level_transitions_start_at_decisions_and_end_at_the_next(rollout):
    _, high = _build(rollout, [rollout.shape[1]])
    assert high["is_decision"].all()
    done = rollout["next", "done"].squeeze(-1)
    for i in range(high.shape[0]):
        b, t = high["row"][i].tolist()
        end = t + int(high["segment_length"][i]) - 1
        # the segment never crosses an episode boundary
        assert not done[b, t:end].any()
        # its next state is the next decision state (or the episode's end)
        assert bool(done[b, end]) or bool(rollout["next", "is_decision"][b, end])
        assert torch.equal(high["next", "observation"][i], rollout["next", "observation"][b, end])
        # the root is the decision row's: the activated option o_t, o-, o+, switch
        for key in ("option", "prev_option", "option_estimate", "switch", "observation"):
            assert torch.equal(high[key][i], rollout[key][b, t]), key


def test_every_segment_gives_exactly_one_high_level_transition(rollout):
    _, high = _build(rollout, [rollout.shape[1]])
    ends = rollout["next", "is_decision"] | rollout["next", "done"]
    assert high.shape[0] == int(ends.sum())


def test_low_level_option_end_and_next_option(rollout):
    low, _ = _build(rollout, [rollout.shape[1]])
    assert low.shape[0] == rollout.shape[0] * (rollout.shape[1] - 1)  # last step waits for its successor
    assert torch.equal(low["next", "option"], low["option"])
    switch = rollout["switch"].squeeze(-1)
    done = rollout["next", "done"].squeeze(-1)
    terminated = rollout["next", "terminated"].squeeze(-1)
    for i in range(low.shape[0]):
        b, t = low["row"][i].tolist()
        expected = bool(terminated[b, t]) or (bool(switch[b, t + 1]) and not bool(done[b, t]))
        assert bool(low["next", "option_end"][i]) == expected
    # both cases occur in this rollout
    assert low["next", "option_end"].any() and not low["next", "option_end"].all()


@pytest.mark.parametrize("sizes", [[1] * 61, [2, 5, 1, 20, 33], [30, 31], [7] * 8 + [5]])
def test_batch_boundaries_do_not_change_the_transitions(rollout, sizes):
    low_ref, high_ref = _build(rollout, [rollout.shape[1]])
    low, high = _build(rollout, sizes)
    assert low.shape == low_ref.shape and high.shape == high_ref.shape
    low, low_ref, high, high_ref = map(_sorted, (low, low_ref, high, high_ref))
    for a, b in ((low, low_ref), (high, high_ref)):
        for key in b.keys(True, True):
            assert torch.equal(a[key], b[key]), key


def _interleaved(td, seed):
    """Each env row as its own worker's stream, cut into random pieces and delivered in a
    random order that keeps every worker's pieces in time order (MultiAsyncCollector's
    shape), sometimes two workers in one batch (MultiSyncCollector's)."""
    gen = torch.Generator().manual_seed(seed)
    td = td.clone()
    td["worker"] = torch.arange(td.shape[0]).view(-1, 1, 1).expand(*td.shape, 1).clone()
    cuts = {}
    for w in range(td.shape[0]):
        sizes, left = [], td.shape[1]
        while left:
            sizes.append(min(left, int(torch.randint(1, 9, (1,), generator=gen))))
            left -= sizes[-1]
        starts = torch.tensor([0, *sizes]).cumsum(0).tolist()
        cuts[w] = [(a, b) for a, b in zip(starts[:-1], starts[1:])]
    batches = []
    while any(cuts.values()):
        ready = [w for w in cuts if cuts[w]]
        w = ready[int(torch.randint(len(ready), (1,), generator=gen))]
        a, b = cuts[w].pop(0)
        others = [v for v in ready if v != w and cuts[v] and cuts[v][0] == (a, b)]
        if others and torch.rand((), generator=gen) < 0.5:  # a synchronous pair
            cuts[others[0]].pop(0)
            batches.append(td[[w, others[0]], a:b])
        else:
            batches.append(td[w, a:b])
    return batches


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interleaved_workers_give_the_transitions_of_one_stream(rollout, seed):
    low_ref, high_ref = _build(rollout, [rollout.shape[1]])
    builder, lows, highs = TransitionBuilder(K), [], []
    batches = _interleaved(rollout, seed)
    for i, batch in enumerate(batches):
        if i == len(batches) // 2:  # a checkpoint in the middle keeps every worker's steps
            state = builder.state_dict()
            assert set(state.get("workers", {})) | {0} == {0, 1, 2}
            builder = TransitionBuilder(K)
            builder.load_state_dict(state)
        low, high = builder(batch)
        lows.append(low)
        highs.append(high)
    low, high = _sorted(torch.cat(lows)), _sorted(torch.cat(highs))
    low_ref, high_ref = _sorted(low_ref), _sorted(high_ref)
    assert low.shape == low_ref.shape and high.shape == high_ref.shape
    for a, b in ((low, low_ref), (high, high_ref)):
        for key in b.keys(True, True):
            assert torch.equal(a[key], b[key]), key


def test_interleaved_workers_without_their_tag_lose_steps(rollout):
    """The control: the same deliveries without "worker" cannot be told apart."""
    low_ref, _ = _build(rollout, [rollout.shape[1]])
    builder, n = TransitionBuilder(K), 0
    for batch in _interleaved(rollout, 0):
        low, _ = builder(batch.exclude("worker"))
        n += low.shape[0]
    assert n != low_ref.shape[0]


def test_broken_continuity_drops_the_kept_steps(rollout):
    td = rollout.clone()
    td["collector", "traj_ids"] = torch.zeros(td.shape, dtype=torch.long)
    builder = TransitionBuilder(K)
    builder(td[:, :10])
    later = td[:, 10:20].clone()
    later["collector", "traj_ids"] += 99  # not the trajectory the kept steps belong to
    low, high = builder(later)
    assert low["row"][:, 1].min() >= 10  # the kept step 9 is not emitted
    assert high["row"][:, 1].min() >= 10


def test_a_builder_started_mid_episode_drops_segments_without_a_start(rollout):
    not_decision = (~rollout["is_decision"][0, :, 0]).nonzero()
    t0 = int(not_decision[0])
    _, high = TransitionBuilder(K)(rollout[:, t0:])
    assert high["is_decision"].all()
    assert (high["row"][:, 1] >= t0).all()


def _runs_by_hand(episode_rows):
    """Lengths of the completed runs of equal consecutive options, episode by episode."""
    runs, current = [], 0
    option, init, done = episode_rows["option"], episode_rows["is_init"], episode_rows["next", "done"]
    for t in range(episode_rows.shape[0]):
        if t > 0 and not init[t] and not torch.equal(option[t], option[t - 1]) and current:
            runs.append(current)
            current = 0
        current = 1 if init[t] else current + 1
        if done[t]:
            runs.append(current)
            current = 0
    return runs


def test_run_lengths_and_switch_rate(rollout):
    first = int(rollout[0]["is_init"].squeeze(-1).nonzero()[1])  # start at the second episode
    rows = rollout[0, first:]
    assert sorted(option_run_lengths(rows).tolist()) == sorted(float(x) for x in _runs_by_hand(rows))
    rate = switch_rate(rollout)
    decision = rollout["is_decision"] & ~rollout["is_init"]
    assert rate == pytest.approx(rollout["switch"][decision].float().mean().item())


def test_bad_input_names_the_fix(rollout):
    with pytest.raises(KeyError, match="OptionScheduler"):
        TransitionBuilder(K)(rollout.exclude("is_decision"))
    with pytest.raises(ValueError, match="k"):
        TransitionBuilder(0)


def test_dropping_cut_segments_leaves_out_only_the_time_limit_s_short_ones():
    config = replace_settings(HASConfig(), {"scheduler.option_dim": 2, "scheduler.k": K, "network.hidden": (16,)})
    # 31 steps: an episode that runs to the limit ends in a 1-step segment
    env = make_has_env("PointMass", config, seed=1, num_envs=3, max_episode_steps=31)
    torch.manual_seed(1)
    rollout = env.rollout(70, make_agent(env, config).policy, break_when_any_done=False)
    b, t = torch.meshgrid(torch.arange(3), torch.arange(70), indexing="ij")
    rollout["row"] = torch.stack([b, t], -1)
    kept = TransitionBuilder(K)(rollout)[1]
    dropped = TransitionBuilder(K, cut_segments="drop")(rollout)[1]
    nxt = kept["next"]
    cut = (nxt["done"] & ~nxt["terminated"]).squeeze(-1) & (kept["segment_length"].squeeze(-1) < K)
    assert cut.any()  # the rollout has episodes that the limit ends mid-segment
    assert torch.equal(_sorted(dropped)["row"], _sorted(kept[~cut])["row"])


def _stream(terminated_at: int | None, length: int = 5):
    """One env, k = 3: an episode of ``length`` steps that the time limit (or a termination at
    ``terminated_at``) ends; decisions at steps 0 and 3."""
    from tensordict import TensorDict

    t = torch.arange(length)
    done = t == length - 1
    terminated = torch.zeros(length, dtype=torch.bool) if terminated_at is None else t == terminated_at
    done = done | terminated
    col = lambda x: x.reshape(1, length, 1)  # noqa: E731
    return TensorDict({
        "is_decision": col(t % K == 0), "option": torch.zeros(1, length, 2), "switch": col(t % K == 0),
        "row": torch.stack([torch.zeros(length, dtype=torch.long), t], -1).unsqueeze(0),
        "next": {"is_decision": col((t + 1) % K == 0), "done": col(done), "terminated": col(terminated),
                 "truncated": col(done & ~terminated), "segment_reward": col(-(t % K + 1.0))},
    }, [1, length])


@pytest.mark.parametrize("mode, lengths", [("keep", [3, 2]), ("drop", [3])])
def test_the_time_limit_s_short_segment_is_kept_or_dropped(mode, lengths):
    _, high = TransitionBuilder(K, cut_segments=mode)(_stream(None))
    assert high["segment_length"].flatten().tolist() == lengths


def test_a_segment_a_termination_ends_is_kept_when_dropping():
    _, high = TransitionBuilder(K, cut_segments="drop")(_stream(terminated_at=4))
    assert high["segment_length"].flatten().tolist() == [3, 2]
    assert high["next", "reward"].flatten().tolist() == [-3.0, -2.0]


def test_marking_keeps_every_segment_and_flags_the_cut_ones():
    stream = _stream(None)
    _, kept = TransitionBuilder(K)(stream)
    _, marked = TransitionBuilder(K, cut_segments="mark")(stream)
    _, dropped = TransitionBuilder(K, cut_segments="drop")(stream)
    assert torch.equal(marked["row"], kept["row"])
    assert marked["next", "segment_cut"].flatten().tolist() == [False, True]
    assert torch.equal(marked[~marked["next", "segment_cut"].flatten()]["row"], dropped["row"])
    # a termination's short segment is the task's outcome: not cut
    _, marked = TransitionBuilder(K, cut_segments="mark")(_stream(terminated_at=4))
    assert marked["next", "segment_cut"].flatten().tolist() == [False, False]


def test_bad_cut_segments():
    with pytest.raises(ValueError, match="cut_segments must be one of"):
        TransitionBuilder(K, cut_segments="truncate")
