"""Train HAS or a baseline on a Fetch task (or the PointMass toy) and print what it achieved.

    python recipes/train.py                                   # HAS on FetchReach, embedded defaults
    python recipes/train.py variant=sac env.task=FetchPush    # any variant, task or value of config.yaml
    python recipes/train.py -m variant=has,sac seed=0,1       # a sweep (sequential; see sweep.py)
    python recipes/train.py resume=runs/2026-12-13/10-00-00_has_FetchReach_s0

A run directory holds CSV scalars, a wandb run (offline unless ``logger.wandb_mode=online``),
the resolved config (``.hydra/config.yaml``), ``checkpoint.pt`` (every
``checkpoint.interval`` iterations and on Ctrl-C/SIGTERM) and ``summary.json``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RL_WARNINGS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import hydra  # noqa: E402
import torch  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from tqdm import tqdm  # noqa: E402
from utils import Loggers, make_train_config, write_summary  # noqa: E402

from torchrl_has.train import Trainer, TrainingStopped  # noqa: E402


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict | None:
    torch.set_num_threads(1)
    # Settings are checked before any env or network is built.
    train_cfg = make_train_config(cfg)
    run_dir = Path(cfg.resume) if cfg.resume else Path(HydraConfig.get().runtime.output_dir)
    loggers = Loggers(cfg, run_dir)
    # a log file (not a terminal) gets a line every 30 s rather than every batch
    bar = tqdm(total=train_cfg.total_frames, unit="frames", dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 30.0)

    def on_batch(frames: int, latest: dict[str, float]) -> None:
        bar.update(frames - bar.n)
        post = {"fps": f"{latest.get('time/fps', 0):.0f}"}
        for key, name in (("eval/success_rate", "eval_success"), ("has/option_length", "opt_len")):
            if key in latest:
                post[name] = f"{latest[key]:.2f}"
        bar.set_postfix(post, refresh=False)

    # Build (or restore) the run, then train.
    if cfg.resume:
        trainer = Trainer.resume(run_dir, log_metrics=loggers, on_batch=on_batch)
        print(f"resuming {run_dir} at env step {trainer.frames}")
    else:
        trainer = Trainer(train_cfg, run_dir, log_metrics=loggers, on_batch=on_batch)
    bar.update(trainer.frames)
    try:
        result = trainer.run()
    except TrainingStopped as stop:
        print(f"\nstopped at env step {trainer.frames}; continue with: "
              f"python recipes/train.py resume={run_dir}  ({stop.checkpoint})")
        return None
    finally:
        bar.close()
        trainer.close()
        loggers.close()

    # Report what was achieved.
    variant = cfg.variant_name
    summary = write_summary(run_dir, variant, trainer.cfg, result)
    final, last = result["final"], result["evals"][-1]
    print(f"\n{variant} on {trainer.cfg.task}, seed {trainer.cfg.seed}: {final['frames']} env steps "
          f"in {final['wall_clock_s']:.0f} s ({final['fps']:.1f} frames/s)")
    print(f"  updates: {final['updates']}")
    print(f"  final eval ({trainer.cfg.eval_episodes} episodes): success rate "
          f"{last['eval/success_rate']:.2f}, return {last['eval/return']:.2f}"
          + (f", option length {last['eval/option_length']:.2f}, switch rate "
             f"{last['eval/switch_rate']:.2f}" if "eval/option_length" in last else ""))
    print(f"  success rate over evaluations {final['mean_success_rate']:.2f}; terminal (last 10%) "
          f"{final['terminal_success_rate']:.2f}")
    print(f"  run directory: {run_dir}")
    return summary


if __name__ == "__main__":
    main()
