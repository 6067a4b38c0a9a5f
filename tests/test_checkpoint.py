"""Checkpoint files: plain contents read with weights_only, rotation, fallback, refusal."""

from __future__ import annotations

import logging
import os
import random
from collections import OrderedDict

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_has.checkpoint import (
    CHECKPOINT,
    PREVIOUS_CHECKPOINT,
    CheckpointError,
    UnsafeCheckpointError,
    from_plain,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
    to_plain,
)


def _state(step: int) -> dict:
    td = TensorDict({"a": torch.arange(6.0).view(3, 2), "nested": {"b": torch.ones(3, 4)}},
                    batch_size=[3])
    sd = OrderedDict(w=torch.full((2,), float(step)))
    sd._metadata = OrderedDict({"": {"version": 1}})
    return {"config": {"seed": 0}, "frames": step, "td": td, "sd": sd,
            "rng": {"numpy": np.random.RandomState(step).get_state(), "python": random.Random(step).getstate()}}


def test_the_plain_form_round_trips_tensordicts_numpy_state_and_metadata():
    state = _state(7)
    back = from_plain(to_plain(state))
    td = back["td"]
    assert isinstance(td, TensorDict) and td.batch_size == torch.Size([3])
    assert td["nested"].batch_size == torch.Size([3])
    assert (td == state["td"]).all()
    assert back["sd"]._metadata == state["sd"]._metadata
    rs = np.random.RandomState()
    rs.set_state(back["rng"]["numpy"])
    assert rs.randint(1 << 30) == np.random.RandomState(7).randint(1 << 30)
    r = random.Random()
    r.setstate(back["rng"]["python"])
    assert r.random() == random.Random(7).random()


def test_a_saved_checkpoint_reads_with_weights_only_and_keeps_the_previous(tmp_path):
    save_checkpoint(_state(1), tmp_path)
    save_checkpoint(_state(2), tmp_path)
    assert not (tmp_path / (CHECKPOINT + ".tmp")).exists()
    # nothing beyond tensors and containers: the default weights-only unpickler reads it
    raw = torch.load(tmp_path / CHECKPOINT, weights_only=True)
    assert raw["frames"] == 2
    assert torch.load(tmp_path / PREVIOUS_CHECKPOINT, weights_only=True)["frames"] == 1
    state, path = load_checkpoint(tmp_path)
    assert (state["frames"], path.name) == (2, CHECKPOINT)


def test_a_truncated_latest_checkpoint_falls_back_to_the_previous(tmp_path, caplog):
    save_checkpoint(_state(1), tmp_path)
    save_checkpoint(_state(2), tmp_path)
    latest = tmp_path / CHECKPOINT
    os.truncate(latest, latest.stat().st_size // 2)
    with caplog.at_level(logging.WARNING, logger="torchrl_has.checkpoint"):
        state, path = load_checkpoint(tmp_path)
    assert (state["frames"], path.name) == (1, PREVIOUS_CHECKPOINT)
    # the warning names both files
    assert str(latest) in caplog.text and str(tmp_path / PREVIOUS_CHECKPOINT) in caplog.text


def test_without_a_good_checkpoint_the_message_says_what_is_wrong(tmp_path):
    save_checkpoint(_state(1), tmp_path)
    os.truncate(tmp_path / CHECKPOINT, 1000)
    with pytest.raises(CheckpointError, match=r"could not be read .*damaged or incomplete; "
                                              r"there is no previous checkpoint"):
        load_checkpoint(tmp_path)
    save_checkpoint(_state(2), tmp_path)  # the damaged one becomes the previous
    os.truncate(tmp_path / CHECKPOINT, 10)
    with pytest.raises(CheckpointError, match="no readable checkpoint in"):
        load_checkpoint(tmp_path)
    with pytest.raises(FileNotFoundError, match="no checkpoint in"):
        load_checkpoint(tmp_path / "elsewhere")


class _Payload:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_a_checkpoint_carrying_a_pickled_callable_is_refused(tmp_path):
    torch.save({"config": {}, "frames": 0, "payload": _Payload()}, tmp_path / CHECKPOINT)
    save_checkpoint(_state(1), tmp_path / "other")
    os.replace(tmp_path / "other" / CHECKPOINT, tmp_path / PREVIOUS_CHECKPOINT)
    with pytest.raises(UnsafeCheckpointError, match=r"holds Python objects other than tensors .*"
                                                    r"(posix|os)\.system.*refusing to load it"):
        read_checkpoint(tmp_path / CHECKPOINT)
    # a refused file is not quietly replaced by its neighbour
    with pytest.raises(UnsafeCheckpointError):
        load_checkpoint(tmp_path)


def test_a_checkpoint_of_the_pickled_format_still_loads(tmp_path):
    # the format before plain contents: TensorDicts and numpy's RNG state pickled as objects
    state = _state(3)
    torch.save(state, tmp_path / CHECKPOINT)
    loaded, _ = load_checkpoint(tmp_path)
    assert (loaded["td"] == state["td"]).all()
    assert np.array_equal(loaded["rng"]["numpy"][1], state["rng"]["numpy"][1])


def test_a_file_that_is_not_a_checkpoint_is_named(tmp_path):
    torch.save({"weights": torch.zeros(2)}, tmp_path / CHECKPOINT)
    with pytest.raises(CheckpointError, match="not a torchrl_has checkpoint"):
        read_checkpoint(tmp_path / CHECKPOINT)
