"""What a run was measured on: the code's commit, the package versions and the machine.

Written into every ``summary.json`` (``recipes/train.py``), so a figure copied into
``docs/results/`` can be traced to the code and setup that produced it without its command.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import torch

PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium-robotics", "gymnasium", "mujoco")
# a copy of the code without its git history (``git archive``) names its commit here
COMMIT_FILE = "COMMIT"


def code_version(root: str | Path | None = None) -> dict:
    """``{"commit", "dirty"}`` of the checkout holding the library (``root``: its top).

    ``dirty`` is whether tracked files differ from the commit (``None`` when unknown). A copy
    without git history reads its commit from a ``COMMIT`` file at its top, if there is one.
    """
    root = Path(root) if root is not None else Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
        return {"commit": commit, "dirty": bool(status.strip())}
    except (OSError, subprocess.SubprocessError):
        pass
    marker = root / COMMIT_FILE
    if marker.is_file():
        return {"commit": marker.read_text().strip(), "dirty": None}
    return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str | None]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def machine() -> dict:
    """The CPU model, its logical cores, torch's threads, and whether a GPU was used."""
    model = platform.processor() or None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "platform": platform.platform(), "python": platform.python_version(),
            "cuda": torch.cuda.is_available()}


def differing_settings(config, defaults, *, prefix: str = "") -> dict:
    """The fields of dataclass ``config`` whose values differ from ``defaults``', flattened
    with dots (``optim.lr``; ``prefix`` goes before each, ``"env."`` for a section)."""
    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for key, value in d.items():
            if isinstance(value, dict):
                out.update(flat(value, f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
        return out

    ours, base = flat(dataclasses.asdict(config), prefix), flat(dataclasses.asdict(defaults), prefix)
    return {key: value for key, value in ours.items() if base.get(key) != value}


def provenance(config=None, defaults=None) -> dict:
    """Everything above in one dict; with ``config`` and ``defaults`` (dataclasses) also the
    settings that differ."""
    out = {"code": code_version(), "packages": package_versions(), "machine": machine()}
    if config is not None and defaults is not None:
        out["settings_differing_from_defaults"] = differing_settings(config, defaults)
    return out
