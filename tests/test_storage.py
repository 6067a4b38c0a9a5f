"""KeySelectingStorage: stores every key, reads back the chosen ones, row for row."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_has.data import KeySelectingStorage
from torchrl_has.settings import replace_settings

KEYS = ["a", ("next", "b")]


def _data(n: int, start: int = 0) -> TensorDict:
    i = torch.arange(start, start + n, dtype=torch.float32)
    return TensorDict({"a": i, "c": -i, "next": {"b": 2 * i, "d": 3 * i}}, [n])


def _buffers(capacity: int = 16):
    rbs = []
    for storage in (KeySelectingStorage(capacity, read_keys=KEYS), LazyTensorStorage(capacity)):
        rb = TensorDictReplayBuffer(storage=storage, batch_size=8)
        rb.extend(_data(10))
        rbs.append(rb)
    return rbs


def test_a_sample_holds_the_read_keys_of_the_sampled_rows():
    rb, _ = _buffers()
    torch.manual_seed(0)
    batch = rb.sample()
    assert set(batch.keys(True, True)) == {"a", ("next", "b"), "index"}
    index = batch["index"]
    assert torch.equal(batch["a"], index.float())  # row i holds a = i
    assert torch.equal(batch["next", "b"], 2 * index.float())
    assert int(index.max()) < 10  # only written rows, though the storage holds 16


def test_reads_equal_the_plain_storage_reads_with_the_other_keys_dropped():
    selecting, plain = _buffers()
    for index in (torch.tensor([0, 9, 3, 3]), torch.tensor([-1, 2]), slice(2, 7), 4):
        got = selecting.storage.get(index)
        want = plain.storage.get(index).select(*KEYS)
        assert (got == want).all(), index
    # after the storage wraps: the rows hold the newest data
    for rb in (selecting, plain):
        rb.extend(_data(10, start=100))
    idx = torch.arange(16)
    assert (selecting.storage.get(idx) == plain.storage.get(idx).select(*KEYS)).all()


def test_the_storage_and_its_checkpoint_keep_every_key():
    rb, _ = _buffers()
    stored = set(rb.storage._storage.keys(True, True))
    assert {"a", "c", ("next", "b"), ("next", "d")} <= stored
    state = rb.state_dict()
    fresh = TensorDictReplayBuffer(storage=KeySelectingStorage(16, read_keys=KEYS), batch_size=8)
    fresh.load_state_dict(state)
    assert len(fresh) == 10
    assert torch.equal(fresh.storage._storage["next", "d"][:10], 3 * torch.arange(10.0))


def test_without_read_keys_it_reads_everything():
    rb = TensorDictReplayBuffer(storage=KeySelectingStorage(16), batch_size=4)
    rb.extend(_data(5))
    assert set(rb.sample().keys(True, True)) == {"a", "c", ("next", "b"), ("next", "d"), "index"}


def test_the_has_trainer_samples_only_what_its_learners_read():
    from torchrl_has.agents.has import HASAgent, HASConfig
    from torchrl.data import Bounded

    agent = HASAgent(replace_settings(HASConfig(), {"scheduler.option_dim": 3, "network.hidden": (16, 16)}), obs_dim=4, state_dim=2,
                     action_spec=Bounded(-1.0, 1.0, shape=(2,)))
    keys = agent.sample_keys()
    assert set(keys) == {"low", "high"}
    # the scheduler's bookkeeping and the policy's other outputs are not read by any learner
    for name in ("low", "high"):
        assert "steps_since_decision" not in keys[name] and "option_estimate" not in keys[name]
    assert ("next", "state") in keys["low"] and ("next", "reward") in keys["high"]
