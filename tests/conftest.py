import os

import pytest
import torch

# One thread each: the suite is sized for a 2-core CPU.
torch.set_num_threads(1)
os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
