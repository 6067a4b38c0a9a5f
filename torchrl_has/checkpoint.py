"""Checkpoint files: plain contents, safe loading, and a previous copy kept beside the latest.

A checkpoint holds tensors and plain containers only, so it is read with
``torch.load(weights_only=True)``: loading a file someone else made cannot run code.
The two kinds of object a run's state holds beyond those (TensorDicts, numpy's RNG state)
are written as tagged plain dicts by :func:`to_plain` and rebuilt by :func:`from_plain`.

:func:`save_checkpoint` writes the new file, flushes it to disk, then rotates: the
checkpoint it replaces becomes ``checkpoint.prev.pt``. :func:`load_checkpoint` falls back to
that previous copy, with a warning naming both files, when the latest cannot be read.
"""

from __future__ import annotations

import logging
import os
import pickle
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
PREVIOUS_CHECKPOINT = "checkpoint.prev.pt"
_TD, _ND, _BATCH = "__tensordict__", "__ndarray__", "__batch_size__"

# Checkpoints written before the plain format held TensorDicts and a numpy array as pickled
# objects: exactly these constructors may run when one of those is read (no other global).
_LEGACY_GLOBALS = ("tensordict._td.TensorDict", "tensordict._reductions._make_td",
                   "numpy.ndarray", "numpy.dtype", "numpy._core.multiarray._reconstruct",
                   "numpy.dtypes.UInt32DType")


class CheckpointError(RuntimeError):
    """A checkpoint could not be read (damaged, incomplete, or not a checkpoint)."""


class UnsafeCheckpointError(CheckpointError):
    """A checkpoint holds Python objects other than tensors and plain containers."""


def to_plain(obj):
    """``obj`` with every TensorDict and numpy array replaced by a tagged plain dict."""
    if isinstance(obj, TensorDictBase):
        return {_TD: {key: to_plain(value) for key, value in obj.items()},
                _BATCH: list(obj.batch_size)}
    if isinstance(obj, np.ndarray):
        return {_ND: obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, dict):
        return _same_dict(obj, to_plain)
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_plain(value) for value in obj)
    return obj


def _same_dict(obj: dict, convert) -> dict:
    # OrderedDicts stay so, with their ``_metadata`` (state dicts keep batch sizes there)
    out = OrderedDict() if isinstance(obj, OrderedDict) else {}
    for key, value in obj.items():
        out[key] = convert(value)
    if hasattr(obj, "_metadata"):
        out._metadata = convert(obj._metadata)
    return out


def from_plain(obj):
    """Inverse of :func:`to_plain`."""
    if isinstance(obj, dict):
        if _TD in obj:
            return TensorDict({k: from_plain(v) for k, v in obj[_TD].items()},
                              batch_size=obj[_BATCH])
        if _ND in obj:
            return np.asarray(obj[_ND], dtype=obj["dtype"])
        return _same_dict(obj, from_plain)
    if isinstance(obj, (list, tuple)):
        return type(obj)(from_plain(value) for value in obj)
    return obj


def save_checkpoint(state: dict, run_dir: str | Path) -> Path:
    """Writes ``state`` to ``run_dir/checkpoint.pt``; the one it replaces is kept as
    ``checkpoint.prev.pt``. A crash at any point leaves at least one complete checkpoint."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path, prev, tmp = run_dir / CHECKPOINT, run_dir / PREVIOUS_CHECKPOINT, run_dir / (CHECKPOINT + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(to_plain(state), f)
        f.flush()
        os.fsync(f.fileno())
    if path.exists():
        os.replace(path, prev)
    os.replace(tmp, path)
    _fsync_dir(run_dir)
    return path


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_checkpoint(path: str | Path) -> dict:
    """One checkpoint file, read with ``weights_only=True``.

    Raises:
        UnsafeCheckpointError: it holds a Python object other than tensors and plain
            containers (refused: loading it could run code).
        CheckpointError: the file is damaged or not a checkpoint.
    """
    path = Path(path)
    try:
        state = torch.load(path, weights_only=True)
    except pickle.UnpicklingError as err:
        unsafe = _unsafe_globals(path)
        if unsafe is None or not set(unsafe) <= set(_LEGACY_GLOBALS):
            raise UnsafeCheckpointError(
                f"{path} holds Python objects other than tensors and plain containers "
                f"({', '.join(unsafe) if unsafe else err}); refusing to load it, since "
                "unpickling them could run arbitrary code. Only load checkpoints written "
                "by torchrl_has."
            ) from None
        state = _read_legacy(path)
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as err:
        raise CheckpointError(f"{path} could not be read ({type(err).__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else ''}); "
                              "the file is damaged or incomplete") from err
    if not isinstance(state, dict) or "config" not in state:
        raise CheckpointError(f"{path} is not a torchrl_has checkpoint (no 'config' entry)")
    return from_plain(state)


def _unsafe_globals(path: Path) -> list[str] | None:
    try:
        return torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception:  # noqa: BLE001 - a file this damaged is reported by the caller
        return None


def _read_legacy(path: Path) -> dict:
    """A checkpoint of the pickled format: only the allow-listed constructors may run."""
    import importlib

    allowed = []
    for name in _LEGACY_GLOBALS:
        module, attr = name.rsplit(".", 1)
        try:
            allowed.append(getattr(importlib.import_module(module), attr))
        except (ImportError, AttributeError):
            continue
    with torch.serialization.safe_globals(allowed):
        return torch.load(path, weights_only=True)


def load_checkpoint(run_dir: str | Path) -> tuple[dict, Path]:
    """The latest readable checkpoint of ``run_dir`` and the file it came from.

    Falls back to ``checkpoint.prev.pt`` when ``checkpoint.pt`` is missing or damaged (a
    warning names both). A checkpoint refused as unsafe is not fallen back from: it is
    reported, since a file someone replaced is no reason to trust its neighbour silently.
    """
    run_dir = Path(run_dir)
    path, prev = run_dir / CHECKPOINT, run_dir / PREVIOUS_CHECKPOINT
    if not path.exists() and not prev.exists():
        raise FileNotFoundError(f"no checkpoint in {run_dir} (looked for {CHECKPOINT} and "
                                f"{PREVIOUS_CHECKPOINT})")
    first_error = None
    if path.exists():
        try:
            return read_checkpoint(path), path
        except UnsafeCheckpointError:
            raise
        except CheckpointError as err:
            first_error = err
    if not prev.exists():
        raise CheckpointError(f"{first_error}; there is no previous checkpoint "
                              f"({prev}) to fall back to")
    try:
        state = read_checkpoint(prev)
    except UnsafeCheckpointError:
        raise
    except CheckpointError as err:
        raise CheckpointError(f"no readable checkpoint in {run_dir}: {first_error or 'latest missing'}"
                              f"; and {err}") from None
    log.warning("%s: %s; falling back to the previous checkpoint %s",
                path, first_error or "missing", prev)
    return state, prev
