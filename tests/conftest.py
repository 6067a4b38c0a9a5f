import os

import pytest
import torch

from torchrl_has.settings import replace_settings
from torchrl_has.train import TrainConfig, train

# One thread each: the suite is sized for a 2-core CPU.
torch.set_num_threads(1)
os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


# a toy run small enough for the default suite
TINY_RUN = {"collector.total_frames": 96, "collector.frames_per_batch": 12, "env.num_envs": 2,
            "collector.warmup_frames": 24, "replay_buffer.batch_size": 8, "replay_buffer.size": 1000,
            "eval.interval": 2, "eval.episodes": 2, "eval.envs": 2}


@pytest.fixture(scope="session")
def pm_run(tmp_path_factory):
    """A real (tiny) HAS training run on the toy, with its checkpoint (shared: read it, add files)."""
    run_dir = tmp_path_factory.mktemp("pm_run")
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "scheduler.option_dim": 2,
                                           "network.hidden": (8,), **TINY_RUN})
    train(cfg, run_dir)
    return run_dir
