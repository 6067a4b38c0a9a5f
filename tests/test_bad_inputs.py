"""docs/BAD_INPUTS.md's table of bad settings: each row's overrides give its message, word for word."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_has.settings import ConfigError

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from utils import load_config  # noqa: E402


def _rows() -> list[tuple[str, str]]:
    text = (ROOT / "docs" / "BAD_INPUTS.md").read_text()
    section = text.split("## Settings", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([^`]+)` \| (.+) \|$", section, flags=re.M)


def test_the_table_covers_at_least_twenty_settings():
    assert len(_rows()) >= 20


@pytest.mark.parametrize("overrides, message", _rows())
def test_each_bad_setting_gives_the_documented_message(overrides, message):
    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        cfg = compose("config", overrides=overrides.split())
    with pytest.raises(ConfigError) as err:
        load_config(cfg)
    assert str(err.value) == message
