"""Videos of deterministic evaluation episodes with the active option drawn on every frame.

Fetch tasks are rendered off-screen by MuJoCo (``mujoco.Renderer`` on the env's model and data,
the gymnasium-robotics default camera; ~0.1 s a 480x360 frame here). MuJoCo picks its GL
backend when it is first imported, and ``import torchrl_has`` already imports it (through
torchrl), so set ``MUJOCO_GL=egl`` in the environment, or in ``os.environ`` at the top of a
script before any other import (``recipes/eval_video.py`` does); without it MuJoCo takes GLFW,
which needs a display. The PointMass toy has no
renderer: its frames are drawn with matplotlib (the arena, the goal disc and the route so far
coloured by option).

Each frame carries an overlay: the episode and step, the active option's values (with a bar
per dimension and the option's colour from :func:`~torchrl_has.analysis.options.option_colors`),
the switch probability at decision steps, a red border and ``SWITCH`` on the frame where a new
option starts, the switch count, and the success flag. Frame 0 is the reset state; frame t
the state after step t, labelled with the option that moved it there.

Files: ``.mp4`` needs an imageio ffmpeg backend (``imageio[ffmpeg]`` or ``imageio[pyav]``, not
dependencies of this project); without one :func:`write_video` writes a GIF with Pillow (which
matplotlib already requires). :func:`log_video` also hands the frames to the run's TorchRL
``CSVLogger`` (``csv/<exp_name>/videos/<name>_<step>.pt``: its ``mp4`` format needs
torchcodec, absent here, so the tensor format is used).

Example:
    >>> from torchrl_has.train import load_trained                        # doctest: +SKIP
    >>> cfg, agent = load_trained("runs/has_FetchPush_s0")                 # doctest: +SKIP
    >>> frames, episodes = record_episodes(cfg, agent, episodes=1)         # doctest: +SKIP
    >>> write_video(frames, "eval.mp4")  # GIF when no mp4 backend         # doctest: +SKIP
"""

from __future__ import annotations

import importlib.util
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_has import _keys
from torchrl_has.analysis.options import make_eval_env, option_colors, run_episode
from torchrl_has.envs import FETCH_TASKS, _canonical_task, is_point_mass

__all__ = [
    "EpisodeRecord",
    "FetchRenderer",
    "PointMassRenderer",
    "draw_overlay",
    "log_video",
    "mp4_available",
    "record_episodes",
    "write_video",
]

log = logging.getLogger(__name__)

# gymnasium-robotics' DEFAULT_CAMERA_CONFIG of the Fetch tasks
FETCH_CAMERA = {"distance": 2.5, "azimuth": 132.0, "elevation": -14.0, "lookat": (1.3, 0.75, 0.55)}


# --- renderers ----------------------------------------------------------------------------------
class FetchRenderer:
    """Off-screen MuJoCo frames of a Fetch env (the TorchRL env of :func:`make_eval_env`).

    Args:
        env: a single Fetch env built by :func:`torchrl_has.envs.make_env` (or with the HAS
            scheduler appended).
        width, height: frame size in pixels (the off-screen buffer is enlarged if needed).
        camera: free-camera settings (``distance``, ``azimuth``, ``elevation``, ``lookat``) or
            the name of a camera of the model.

    Raises:
        RuntimeError: when no off-screen GL context can be made (the message names
            ``MUJOCO_GL``).
    """

    def __init__(self, env, width: int = 480, height: int = 360, camera: dict | str | None = None) -> None:
        import mujoco

        self.unwrapped = env.base_env.unwrapped
        model = self.unwrapped.model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        try:
            self.renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as err:  # the GL error types differ between backends
            raise RuntimeError(_gl_hint(err)) from err
        if isinstance(camera, str):
            self.camera: object = camera
        else:
            cam = mujoco.MjvCamera()
            settings = {**FETCH_CAMERA, **(camera or {})}
            cam.distance, cam.azimuth, cam.elevation = (
                settings["distance"], settings["azimuth"], settings["elevation"])
            cam.lookat[:] = settings["lookat"]
            self.camera = cam

    def __call__(self, td: TensorDictBase | None = None) -> np.ndarray:
        """The current frame, ``[H, W, 3]`` uint8."""
        # moves the target marker to the goal (what the env's own render() does first)
        self.unwrapped._render_callback()
        self.renderer.update_scene(self.unwrapped.data, camera=self.camera)
        return self.renderer.render().copy()

    def reset(self) -> None:
        """Called at the start of each episode (nothing to forget)."""

    def close(self) -> None:
        self.renderer.close()


def _gl_hint(err: Exception) -> str:
    """Why off-screen rendering failed, and what to do about it."""
    from mujoco.rendering.classic import gl_context

    at_import = getattr(gl_context, "_MUJOCO_GL", None)  # what mujoco read when imported
    now = os.environ.get("MUJOCO_GL")
    msg = f"MuJoCo off-screen rendering failed ({err})."
    if at_import is not None and at_import != (now or "").lower():
        msg += (f" mujoco was imported with MUJOCO_GL={at_import or '(unset)'} (GLFW needs a "
                f"display); MUJOCO_GL={now!r} was set too late.")
    return msg + (" Set MUJOCO_GL=egl (or osmesa) in the environment, or in os.environ before "
                  "importing torchrl_has or mujoco.")


class PointMassRenderer:
    """Matplotlib frames of the PointMass toy: arena, goal disc, start, route coloured by option."""

    def __init__(self, env, width: int = 400, height: int = 400, color_mode: str = "wheel",
                 discrete: bool = False) -> None:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.base = env.base_env
        self.color_mode, self.discrete = color_mode, discrete
        dpi = 100
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.02, 0.02, 0.96, 0.96))
        self.reset()

    def reset(self) -> None:
        self.points: list[np.ndarray] = []
        self.colors: list[np.ndarray] = []

    def __call__(self, td: TensorDictBase) -> np.ndarray:
        from matplotlib.patches import Circle

        pos = td.get(("next", _keys.STATE), None)
        if pos is None:  # the reset tensordict
            pos, color = td.get(_keys.STATE), np.array([0.2, 0.2, 0.9])
        elif td.get(_keys.OPTION, None) is None:  # a flat agent
            color = np.array([0.3, 0.3, 0.3])
        else:
            color = option_colors(td.get(_keys.OPTION).numpy(), self.color_mode, self.discrete)
        self.points.append(pos.numpy().astype(float))
        self.colors.append(np.asarray(color, dtype=float))
        ax = self.ax
        ax.clear()
        goal = self.base._goal.numpy().reshape(-1)[:2]
        ax.add_patch(Circle(goal, self.base.goal_radius, color="red", alpha=0.25))
        ax.plot(*goal, marker="*", color="red", ms=14, ls="")
        pts = np.stack(self.points)
        ax.plot(pts[:, 0], pts[:, 1], color="lightskyblue", lw=4, alpha=0.6)
        ax.scatter(pts[1:, 0], pts[1:, 1], c=np.stack(self.colors[1:]) if len(pts) > 1 else None,
                   s=18, zorder=3)
        ax.plot(*pts[0], marker="*", color="blue", ms=14, ls="")
        ax.plot(*pts[-1], marker="o", color="black", ms=9, mfc="none", mew=2)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        pass


def make_renderer(cfg, env, *, width: int = 480, height: int = 360, camera=None,
                  color_mode: str = "wheel"):
    """The renderer for the run's task: MuJoCo for Fetch, matplotlib for the toy."""
    task = _canonical_task(cfg.env.task)
    if task in FETCH_TASKS:
        return FetchRenderer(env, width, height, camera)
    if is_point_mass(task):
        return PointMassRenderer(env, width, height, color_mode, cfg.scheduler is not None and cfg.scheduler.discrete)
    raise ValueError(f"no renderer for task {task!r}")


# --- overlay --------------------------------------------------------------------------------------
def _font(size: int, mono: bool = False):
    from PIL import ImageFont

    # matplotlib ships DejaVu fonts: the same text on every machine
    import matplotlib

    name = "DejaVuSansMono.ttf" if mono else "DejaVuSans.ttf"
    path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name
    try:
        return ImageFont.truetype(str(path), size)
    except OSError:
        return ImageFont.load_default()


@dataclass
class FrameInfo:
    """What the overlay of one frame shows."""

    episode: int
    step: int
    max_steps: int
    option: np.ndarray | None = None
    switched: bool = False
    decision: bool = False
    beta: float | None = None
    switches: int = 0
    success: bool = False


def draw_overlay(frame: np.ndarray, info: FrameInfo, *, color_mode: str = "wheel",
                 discrete: bool = False) -> np.ndarray:
    """Draws the option, the step and switch events onto a ``[H, W, 3]`` uint8 frame.

    Example:
        >>> frame = np.zeros((120, 200, 3), dtype=np.uint8)
        >>> out = draw_overlay(frame, FrameInfo(0, 3, 50, np.array([0.5, -0.2]), switched=True))
        >>> out.shape, bool((out != 0).any())
        ((120, 200, 3), True)
    """
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    w, h = img.size
    scale = max(w / 480, 0.5)
    small, mono = _font(int(13 * scale)), _font(int(12 * scale), mono=True)
    pad = int(6 * scale)
    bar_h = int(44 * scale)
    draw.rectangle((0, 0, w, bar_h), fill=(0, 0, 0, 150))
    draw.text((pad, pad), f"episode {info.episode + 1}  step {info.step}/{info.max_steps}",
              font=small, fill=(255, 255, 255, 255))
    if info.option is not None:
        option = np.asarray(info.option, dtype=float).reshape(-1)
        color = tuple(int(255 * c) for c in option_colors(option, color_mode, discrete)) + (255,)
        values = " ".join(f"{v:+.2f}" for v in option[:8]) + (" …" if len(option) > 8 else "")
        sw = int(14 * scale)
        y = pad + int(18 * scale)
        draw.rectangle((pad, y, pad + sw, y + sw), fill=color, outline=(255, 255, 255, 255))
        draw.text((pad + sw + pad, y), f"option [{values}]", font=mono, fill=(255, 255, 255, 255))
        # one bar per dimension, right-aligned: the option's shape at a glance
        n = min(len(option), 12)
        bw = int(10 * scale)
        x0 = w - pad - n * (bw + 2)
        mid = bar_h // 2
        draw.line((x0 - 2, mid, w - pad, mid), fill=(200, 200, 200, 255))
        for i, v in enumerate(option[:n]):
            x = x0 + i * (bw + 2)
            top = mid - int(v * (bar_h // 2 - pad))
            draw.rectangle((x, min(mid, top), x + bw, max(mid, top)), fill=color)
    right = []
    if info.decision and info.beta is not None and info.step > 1:
        right.append(f"decision, beta={info.beta:.2f}")
    right.append(f"switches: {info.switches}")
    text = "   ".join(right)
    tw = draw.textlength(text, font=small)
    draw.rectangle((0, h - int(22 * scale), w, h), fill=(0, 0, 0, 120))
    draw.text((w - pad - tw, h - int(19 * scale)), text, font=small, fill=(255, 255, 255, 255))
    if info.success:
        draw.text((pad, h - int(19 * scale)), "success", font=small, fill=(80, 255, 80, 255))
    if info.switched:
        border = max(3, int(4 * scale))
        draw.rectangle((0, 0, w - 1, h - 1), outline=(255, 40, 40, 255), width=border)
        big = _font(int(22 * scale))
        label = "SWITCH" if info.step > 1 else "FIRST OPTION"
        lw = draw.textlength(label, font=big)
        draw.text(((w - lw) / 2, bar_h + pad), label, font=big, fill=(255, 40, 40, 255))
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))


# --- recording ------------------------------------------------------------------------------------
@dataclass
class EpisodeRecord:
    """One recorded episode: its length, success, switch steps and option lengths."""

    steps: int
    success: bool
    switches: list[int]
    option_lengths: list[int]


def _frame_info(td: TensorDictBase, t: int, episode: int, max_steps: int, switches: int) -> FrameInfo:
    if t == 0:
        return FrameInfo(episode, 0, max_steps)
    option = td.get(_keys.OPTION, None)
    has_options = option is not None
    prev = td.get(_keys.PREV_OPTION, None) if has_options else None
    is_init = bool(td.get(_keys.IS_INIT, torch.zeros(1, dtype=torch.bool)).any())
    switched = has_options and (is_init or bool((option != prev.to(option.dtype)).any()))
    beta = td.get(_keys.BETA, None)
    decision = td.get(_keys.IS_DECISION, None)
    return FrameInfo(
        episode, t, max_steps,
        option=option.numpy() if has_options else None,
        switched=switched,
        decision=bool(decision.any()) if decision is not None else False,
        beta=float(beta.reshape(-1)[0]) if beta is not None else None,
        switches=switches + int(switched and not is_init),
        success=bool(td.get(("next", _keys.IS_SUCCESS)).any()),
    )


@torch.no_grad()
def record_episodes(
    cfg,
    agent,
    *,
    episodes: int = 1,
    seed: int = 0,
    width: int = 480,
    height: int = 360,
    camera: dict | str | None = None,
    goal: Sequence[float] | None = None,
    overlay: bool = True,
    color_mode: str = "wheel",
    hold: int = 5,
) -> tuple[list[np.ndarray], list[EpisodeRecord]]:
    """Renders ``episodes`` deterministic evaluation episodes (one env, reset between them).

    Args:
        cfg: the run's :class:`~torchrl_has.train.TrainConfig`.
        agent: the trained agent (HAS: the option is drawn; flat SAC: only the step).
        episodes: number of episodes, one after the other in one frame list.
        seed: the env seed (the episodes' start states) and the switch sampling's seed.
        width, height: frame size.
        camera: see :class:`FetchRenderer`.
        goal: places every episode's goal by hand.
        overlay: draw the option and switch events.
        color_mode: the option colour map (see ``option_colors``).
        hold: the last frame of each episode is repeated this many times (a pause).

    Returns:
        ``(frames, records)``: ``[H, W, 3]`` uint8 frames and one :class:`EpisodeRecord` per
        episode.
    """
    from torchrl_has.train import episode_limit

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env = make_eval_env(cfg, seed=seed)
    discrete = bool(getattr(getattr(agent, "config", None), "discrete", False))
    renderer = None
    frames: list[np.ndarray] = []
    records: list[EpisodeRecord] = []
    try:
        renderer = make_renderer(cfg, env, width=width, height=height, camera=camera,
                                 color_mode=color_mode)
        max_steps = episode_limit(env)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            for ep in range(episodes):
                renderer.reset()
                state = {"switches": 0}

                def callback(td: TensorDictBase, t: int, ep: int = ep, state: dict = state) -> None:
                    frame = renderer(td)
                    info = _frame_info(td, t, ep, max_steps, state["switches"])
                    state["switches"] = info.switches
                    if overlay:
                        frame = draw_overlay(frame, info, color_mode=color_mode, discrete=discrete)
                    frames.append(frame)

                rollout = run_episode(env, agent.policy, max_steps, goal=goal, callback=callback)
                frames.extend([frames[-1]] * hold)
                records.append(_episode_record(rollout))
    finally:
        if renderer is not None:
            renderer.close()
        env.close()
    return frames, records


def _episode_record(rollout: TensorDictBase) -> EpisodeRecord:
    from torchrl_has.analysis.options import option_changes

    success = bool(rollout.get(("next", _keys.IS_SUCCESS))[-1])
    if _keys.OPTION not in rollout.keys():
        return EpisodeRecord(rollout.shape[0], success, [], [])
    changes = option_changes(rollout.get(_keys.OPTION).numpy()).tolist()
    bounds = [0, *changes, rollout.shape[0]]
    return EpisodeRecord(rollout.shape[0], success, changes,
                         [b - a for a, b in zip(bounds[:-1], bounds[1:])])


# --- files and loggers ----------------------------------------------------------------------------
def mp4_available() -> bool:
    """Whether imageio has a backend that writes mp4 here (imageio-ffmpeg or PyAV)."""
    return importlib.util.find_spec("imageio") is not None and (
        importlib.util.find_spec("imageio_ffmpeg") is not None
        or importlib.util.find_spec("av") is not None
    )


def write_video(frames: Sequence[np.ndarray], path: str | Path, *, fps: int = 10) -> Path:
    """Writes frames to ``path``: mp4 when an imageio backend can, else a GIF beside it.

    A ``.mp4`` path without an mp4 backend becomes ``.gif`` (logged); ``.gif`` is written
    with Pillow.

    Returns:
        The path written.

    Example:
        >>> import tempfile
        >>> frames = [np.full((8, 8, 3), i * 40, dtype=np.uint8) for i in range(3)]
        >>> write_video(frames, Path(tempfile.mkdtemp()) / "v.gif").suffix
        '.gif'
    """
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4":
        if mp4_available():
            import imageio.v3 as iio

            iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264", macro_block_size=1)
            return path
        log.warning("no imageio mp4 backend (pip install 'imageio[ffmpeg]'); writing a GIF instead")
        path = path.with_suffix(".gif")
    if path.suffix != ".gif":
        raise ValueError(f"video path must end in .mp4 or .gif, got {path.name}")
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps),
                   loop=0, optimize=False)
    return path


def log_video(run_dir: str | Path, frames: Sequence[np.ndarray], *, name: str = "eval_video",
              step: int | None = None, fps: int = 10, exp_name: str | None = None) -> Path:
    """Hands the frames to the run's TorchRL ``CSVLogger`` (``csv/<exp_name>/videos/``).

    The experiment is, by default, the run's existing ``csv/<exp_name>`` (the newest if
    several; ``eval`` if none), so the video sits beside the run's scalars; the CSV logger
    writes a ``[1, T, 3, H, W]`` uint8 tensor file (``torch.load`` it).

    Returns:
        The path of the logged file.
    """
    from torchrl.record.loggers import CSVLogger

    csv_root = Path(run_dir) / "csv"
    if exp_name is None:
        exps = sorted((p for p in csv_root.glob("*") if p.is_dir()), key=lambda p: p.stat().st_mtime)
        exp_name = exps[-1].name if exps else "eval"
    logger = CSVLogger(exp_name=exp_name, log_dir=str(csv_root), video_format="pt", video_fps=fps)
    video = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).unsqueeze(0).contiguous()
    logger.log_video(name, video, step=step)
    step_name = step if step is not None else 0
    return csv_root / exp_name / "videos" / f"{name}_{step_name}.pt"

