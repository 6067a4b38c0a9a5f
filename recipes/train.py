"""Train HAS or a baseline on a Fetch task (or the PointMass toy) and print what it achieved.

    python recipes/train.py                                   # has_her on FetchReach, 10k steps (make train)
    python recipes/train.py variant=sac env.task=FetchPush    # any variant, task or value of config.yaml
    python recipes/train.py -m variant=has,sac seed=0,1       # a sweep (sequential; see sweep.py)
    python recipes/train.py resume=runs/2026-12-13/10-00-00_has_FetchReach_s0

A run directory holds CSV scalars, a wandb run (offline unless ``logger.wandb_mode=online``),
the resolved config (``.hydra/config.yaml``), ``checkpoint.pt`` (every
``checkpoint.interval`` iterations and on Ctrl-C/SIGTERM; the one before it is kept as
``checkpoint.prev.pt``) and ``summary.json``.

A run directory has one writer: a run holds an OS lock on ``run.lock`` there while it runs, and a
second run or resume into it exits with 2 (``error: DIR is in use by another run (pid N, started
...)``) before writing anything. A new run refuses a directory that already holds a checkpoint
or ``summary.json``, naming ``resume=DIR`` as the way to continue it.

A resume continues the run with the settings it was started with. It may change only
``collector.total_frames`` (to extend the run), ``checkpoint.interval`` and the logger's
backends, mode and project; any other override is refused by name. A run stopped by SIGINT
or SIGTERM exits with 130 or 143 after writing its checkpoint; a bad setting exits with 2; a
loss or gradient turned non-finite stops the run with one ``error:`` line and exit code 3.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RL_WARNINGS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))
# TorchRL's INFO lines ("Initialized LazyTensorStorage ...") would break the progress bar
logging.getLogger("torchrl").setLevel(logging.WARNING)

import hydra  # noqa: E402
import torch  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402
from tqdm import tqdm  # noqa: E402
from utils import Loggers, RecipeConfig, load_config, write_summary  # noqa: E402

from torchrl_has.checkpoint import CHECKPOINT, PREVIOUS_CHECKPOINT, CheckpointError  # noqa: E402
from torchrl_has.runlock import RunDirInUse, RunLock, lock_run_dir  # noqa: E402
from torchrl_has.settings import ConfigError, describe, matches  # noqa: E402
from torchrl_has.train import Trainer, TrainingDiverged, TrainingStopped  # noqa: E402

# the files a run writes that make a directory a run's (a new run refuses such a directory)
RUN_FILES = (CHECKPOINT, PREVIOUS_CHECKPOINT, "summary.json")
# locks taken before hydra starts (which writes .hydra/ into the run directory at once)
_HELD: dict[Path, RunLock] = {}


def take_run_dir(run_dir: Path, *, resume: bool) -> RunLock:
    """The lock of ``run_dir`` for this process (kept if already held); a new run also
    refuses a directory that holds another run's checkpoint or summary.

    Raises:
        RunDirInUse: another live process writes there.
        ConfigError: a new run into a finished or checkpointed run's directory.
    """
    key = run_dir.resolve()
    lock = _HELD.get(key)
    if lock is None or not lock.held:
        lock = _HELD[key] = lock_run_dir(run_dir)
    if not resume:
        found = [name for name in RUN_FILES if (run_dir / name).exists()]
        if found:
            lock.release()
            raise ConfigError("hydra.run.dir", str(run_dir), f"a directory without a run in it (it "
                              f"holds {', '.join(found)}); continue that run with: python "
                              f"recipes/train.py resume={run_dir}")
    return lock


# What a resume may change: the budget (to extend the run), checkpoint cadence and logging.
# Anything else would make the checkpoint's run another one.
RESUMABLE_KEYS = ("collector.total_frames", "checkpoint.interval", "logger.backends",
                  "logger.wandb_mode", "logger.project")


def resume_config(run_dir: Path, overrides: list[str]) -> tuple[DictConfig, int | None]:
    """The run's own config (``.hydra/config.yaml``) with the overrides a resume allows,
    and the new budget if ``collector.total_frames`` extends the run (checked against the
    checkpoint's env steps once it has loaded). :func:`~utils.load_config` reads it as a
    recorded config: written by the code of the run's day."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if not run_dir.is_dir():
        raise ConfigError("resume", str(run_dir), "an existing run directory")
    saved = run_dir / ".hydra" / "config.yaml"
    if not saved.exists():
        raise ConfigError("resume", str(run_dir), "a run directory of recipes/train.py "
                          f"(it has no {saved.relative_to(run_dir)}; a run started from "
                          "Python resumes with Trainer.resume)")
    # Settings added since the run started are missing from its file: they take their
    # defaults, which only the checks and the loggers read (the run itself is rebuilt from
    # its checkpoint's config, where such settings keep their old behaviour).
    cfg = OmegaConf.load(saved)
    extend_to = None
    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.key_or_group
        if key not in RESUMABLE_KEYS:
            raise ConfigError(key, override.input_line, f"unchanged on a resume ("
                              f"a resume continues the run in {run_dir} with its own settings and "
                              f"may change only {', '.join(RESUMABLE_KEYS)})")
        if key == "collector.total_frames":
            extend_to = override.value()
            if not matches(extend_to, int):
                raise ConfigError(key, extend_to, describe(int))
        else:
            OmegaConf.update(cfg, key, override.value(), merge=False)
    cfg.resume = str(run_dir)
    return cfg, extend_to


def run(cfg: DictConfig, run_dir: Path, *, extend_to: int | None = None) -> int:
    """Trains one run, or continues it (``cfg.resume``; ``extend_to``: a new budget);
    returns the process exit code."""
    torch.set_num_threads(1)
    # Settings are checked before any env or network is built.
    config = load_config(cfg, recorded=bool(cfg.resume))
    with take_run_dir(run_dir, resume=bool(config.resume)):
        return _run_locked(config, run_dir, extend_to)


def _run_locked(config: RecipeConfig, run_dir: Path, extend_to: int | None) -> int:
    bar = None

    def on_batch(frames: int, latest: dict[str, float]) -> None:
        bar.update(frames - bar.n)
        post = {"fps": f"{latest.get('time/fps', 0):.0f}"}
        for key, name in (("eval/success_rate", "eval_success"), ("has/option_length", "opt_len")):
            if key in latest:
                post[name] = f"{latest[key]:.2f}"
        bar.set_postfix(post, refresh=False)

    # Build (or restore) the run; loggers start only once a checkpoint has loaded, so a
    # failed resume leaves the run directory as it was.
    if config.resume:
        trainer = Trainer.resume(run_dir, total_frames=extend_to, on_batch=on_batch)
        # the one training-loop setting a resume may change (the budget is set above)
        trainer.cfg = dataclasses.replace(trainer.cfg, checkpoint=config.checkpoint)
        print(f"resuming {run_dir} at env step {trainer.frames}")
    else:
        trainer = Trainer(config.train_config(), run_dir, on_batch=on_batch)
    loggers = Loggers(config, run_dir)
    if config.resume:
        loggers.trim(trainer.frames)  # rows logged after the checkpoint are logged again
    trainer.log_metrics = loggers
    # a log file (not a terminal) gets a line every 30 s rather than every batch
    bar = tqdm(total=trainer.cfg.collector.total_frames, initial=trainer.frames, unit="frames",
               dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 30.0)
    try:
        result = trainer.run()
    except TrainingStopped as stop:
        print(f"\nstopped at env step {trainer.frames} by signal {stop.signum}; continue with: "
              f"python recipes/train.py resume={run_dir}  ({stop.checkpoint})")
        return stop.exit_code
    except TrainingDiverged as err:
        print(f"\nerror: {err}", file=sys.stderr)
        return err.exit_code
    finally:
        bar.close()
        trainer.close()
        loggers.close()

    # Report what was achieved.
    variant = config.variant_name
    write_summary(run_dir, variant, trainer.cfg, result)
    final, last = result["final"], result["evals"][-1]
    part = final["since_resume"]
    print(f"\n{variant} on {trainer.cfg.env.task}, seed {trainer.cfg.seed}: {final['frames']} env steps "
          f"in {final['wall_clock_s']:.0f} s ({final['fps']:.1f} frames/s)"
          + (f"; since the resume at {part['from_frame']}: {part['frames']} in {part['wall_clock_s']:.0f} s"
             if part["from_frame"] else ""))
    print(f"  updates: {final['updates']}")
    print(f"  final eval ({trainer.cfg.eval.episodes} episodes): success rate "
          f"{last['eval/success_rate']:.2f}, return {last['eval/return']:.2f}"
          + (f", option length {last['eval/option_length']:.2f}, switch rate "
             f"{last['eval/switch_rate']:.2f}" if "eval/option_length" in last else ""))
    print(f"  success rate over evaluations {final['mean_success_rate']:.2f}; terminal (last 10%) "
          f"{final['terminal_success_rate']:.2f}")
    print(f"  run directory: {run_dir}")
    return 0


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        code = run(cfg, Path(HydraConfig.get().runtime.output_dir))
    except (ConfigError, RunDirInUse) as err:
        print(f"error: {err}", file=sys.stderr)
        code = 2
    if code:
        sys.exit(code)


def cli(argv: list[str]) -> int | None:
    """``resume=DIR`` continues that run from its own config, without hydra (which would
    open a new run directory and write its config over the run's); anything else is a
    hydra run."""
    resume = [a for a in argv if a.startswith("resume=") and a != "resume=null"]
    if not resume:
        # a named run directory is locked (and checked) before hydra writes its config there
        named = [a.split("=", 1)[1] for a in argv if a.startswith("hydra.run.dir=")]
        if named and "-m" not in argv and "--multirun" not in argv:
            try:
                take_run_dir(Path(named[-1]).expanduser(), resume=False)
            except (ConfigError, RunDirInUse) as err:
                print(f"error: {err}", file=sys.stderr)
                return 2
        main()
        return None
    run_dir = Path(resume[-1].split("=", 1)[1]).expanduser()
    overrides = [a for a in argv if not a.startswith("resume=")]
    try:
        cfg, extend_to = resume_config(run_dir, overrides)  # reads only
        take_run_dir(run_dir, resume=True)
        return run(cfg, run_dir, extend_to=extend_to)
    except (ConfigError, CheckpointError, FileNotFoundError, RunDirInUse) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(cli(sys.argv[1:]))
