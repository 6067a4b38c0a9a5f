"""Evaluation videos: frames rendered (MuJoCo for Fetch, matplotlib for the toy), the overlay,
the file written (GIF without an mp4 backend), the logger, and the recipe."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from torchrl_has.analysis import video
from torchrl_has.analysis.video import (
    FrameInfo,
    draw_overlay,
    log_video,
    record_episodes,
    write_video,
)
from torchrl_has.train import TrainConfig, load_trained, make_agent, make_train_env, train
from torchrl_has.settings import replace_settings

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import eval_video  # noqa: E402

HOLD = 5


@pytest.fixture(scope="module")
def pm_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("pm_video_run")
    train(replace_settings(TrainConfig(), {"env.task": "PointMass", "collector.total_frames": 96, "collector.frames_per_batch": 12, "env.num_envs": 2, "collector.warmup_frames": 24, "replay_buffer.batch_size": 8, "replay_buffer.size": 1000, "eval.interval": 2, "eval.episodes": 2, "eval.envs": 2, "scheduler.option_dim": 2, "network.hidden": (8,)}),
          run_dir)
    return run_dir


def test_overlay_draws_the_option_and_the_switch():
    frame = np.full((120, 160, 3), 128, dtype=np.uint8)
    plain = draw_overlay(frame, FrameInfo(0, 4, 50, np.array([0.9, -0.1])))
    switched = draw_overlay(frame, FrameInfo(0, 4, 50, np.array([0.9, -0.1]), switched=True))
    assert plain.shape == frame.shape and plain.dtype == np.uint8
    assert (plain != frame).any()  # the text bars
    # a red border only on the switch frame
    assert tuple(switched[60, 0]) == (255, 40, 40) and tuple(plain[60, 0]) == (128, 128, 128)


def test_gif_is_written_when_no_mp4_backend(tmp_path, monkeypatch):
    frames = [np.full((32, 48, 3), 20 * i, dtype=np.uint8) for i in range(6)]
    monkeypatch.setattr(video, "mp4_available", lambda: False)
    path = write_video(frames, tmp_path / "v.mp4", fps=5)
    assert path.suffix == ".gif" and path.exists()
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (48, 32) and im.n_frames == 6
        assert im.info["duration"] == 200
    with pytest.raises(ValueError, match="mp4 or .gif"):
        write_video(frames, tmp_path / "v.avi")


def test_toy_episode_frames_and_records(pm_run):
    cfg, agent = load_trained(pm_run)
    frames, records = record_episodes(cfg, agent, episodes=2, seed=3, width=200, height=160, hold=HOLD)
    steps = [r.steps for r in records]
    assert len(frames) == sum(s + 1 + HOLD for s in steps)  # reset frame + one per step + pause
    assert all(f.shape == (160, 200, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[steps[0]])  # the point moved
    for r in records:
        assert sum(r.option_lengths) == r.steps and len(r.option_lengths) == len(r.switches) + 1
    # a red border exactly on the frames after an option change (and on the first option)
    first = frames[: steps[0] + 1]
    red = [t for t, f in enumerate(first) if tuple(f[80, 0]) == (255, 40, 40)]
    assert red == [1] + [s + 1 for s in records[0].switches]


def test_fetch_frames_are_rendered(tmp_path):
    cfg = replace_settings(TrainConfig(), {"env.task": "FetchReach", "scheduler.option_dim": 2, "network.hidden": (8,)})
    env = make_train_env(cfg, seed=0, num_envs=1)
    agent = make_agent(env, cfg)
    env.close()
    try:
        frames, records = record_episodes(cfg, agent, width=160, height=120, hold=0, overlay=False)
    except RuntimeError as err:  # no off-screen GL on this machine
        pytest.skip(str(err))
    assert len(frames) == 51 and records[0].steps == 50
    assert frames[0].shape == (120, 160, 3) and frames[0].std() > 10  # a scene, not a blank
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved
    path = write_video(frames[::10], tmp_path / "reach.gif")
    with Image.open(path) as im:
        assert im.n_frames == 6


def test_frames_are_logged_to_the_runs_csv_logger(tmp_path):
    (tmp_path / "csv" / "has_PointMass_s0" / "scalars").mkdir(parents=True)
    frames = [np.zeros((8, 10, 3), dtype=np.uint8) + i for i in range(4)]
    path = log_video(tmp_path, frames, step=96)
    assert path == tmp_path / "csv" / "has_PointMass_s0" / "videos" / "eval_video_96.pt"
    tensor = torch.load(path)
    assert tensor.shape == (1, 4, 3, 8, 10) and tensor.dtype == torch.uint8
    assert int(tensor[0, 3, 0, 0, 0]) == 3


def test_recipe(pm_run, tmp_path, capsys):
    out = tmp_path / "ev.gif"
    assert eval_video.main([str(pm_run), "--episodes", "1", "--width", "240", "--height", "200",
                            "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.format == "GIF" and im.size == (240, 200) and im.n_frames > 10
        im.seek(3)
        assert len(set(im.convert("L").getdata())) > 5
    logged = list((pm_run / "csv").rglob("eval_video_*.pt"))
    assert len(logged) == 1
    assert "episode 1:" in capsys.readouterr().out
