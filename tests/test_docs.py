"""The README's example runs as written, and the recipe's config agrees with the code's defaults."""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import yaml

from torchrl_has.agent import HASConfig
from torchrl_has.train import TrainConfig

ROOT = Path(__file__).resolve().parents[1]


def test_readme_composition_example_runs():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = next(b for b in blocks if "TransitionBuilder" in b)
    namespace: dict = {}
    exec(compile(example, "README.md", "exec"), namespace)
    low, high = namespace["low"], namespace["high"]
    assert low.numel() > 0 and high.numel() > 0
    assert "option_end" in low["next"].keys()


def test_recipe_config_matches_dataclass_defaults():
    cfg = yaml.safe_load((ROOT / "recipes" / "config.yaml").read_text())
    sys.path.insert(0, str(ROOT / "recipes"))
    from omegaconf import OmegaConf
    from utils import make_train_config

    train_cfg = make_train_config(OmegaConf.create(cfg))
    defaults = TrainConfig()
    agent_defaults = HASConfig(total_steps=defaults.total_frames)
    for field in dataclasses.fields(TrainConfig):
        if field.name != "agent":
            assert getattr(train_cfg, field.name) == getattr(defaults, field.name), field.name
    for field in dataclasses.fields(HASConfig):
        assert getattr(train_cfg.agent, field.name) == getattr(agent_defaults, field.name), field.name
