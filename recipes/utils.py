"""Factories for the training recipe: config -> library settings, loggers."""

from __future__ import annotations

import json
import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_has.agent import HASConfig
from torchrl_has.train import HERConfig, TrainConfig


def make_train_config(cfg: DictConfig) -> TrainConfig:
    """Maps the hydra config groups onto :class:`TrainConfig` (validated before any work)."""
    agent = HASConfig(
        option_dim=cfg.scheduler.option_dim,
        k=cfg.scheduler.k,
        discrete=cfg.scheduler.discrete,
        termination=cfg.scheduler.termination,
        eta=cfg.scheduler.eta,
        ell=cfg.scheduler.ell,
        incentive_sign=cfg.scheduler.incentive_sign,
        beta_temperature=cfg.scheduler.beta_temperature,
        beta_scale=cfg.scheduler.beta_scale,
        eval_switch=cfg.eval.switch,
        xi=cfg.scheduler.xi,
        discriminator_input=cfg.discriminator.input,
        discriminator_learn_std=cfg.discriminator.learn_std,
        low_level_input=cfg.low_level.input,
        low_level_action_scale=cfg.low_level.action_scale,
        low_level_alpha=cfg.low_level.alpha,
        hidden=tuple(cfg.network.hidden),
        gamma_high=cfg.optim.gamma_high,
        gamma_low=cfg.optim.gamma_low,
        tau=cfg.optim.tau,
        lr=cfg.optim.lr,
        alpha_init=cfg.optim.alpha_init,
        total_steps=cfg.collector.total_frames,
    )
    train_cfg = TrainConfig(
        task=cfg.env.task,
        seed=cfg.seed,
        algorithm=cfg.algorithm,
        action_repeat=cfg.action_repeat,
        total_frames=cfg.collector.total_frames,
        frames_per_batch=cfg.collector.frames_per_batch,
        num_envs=cfg.env.num_envs,
        warmup_frames=cfg.collector.warmup_frames,
        low_updates_per_frame=cfg.optim.low_updates_per_frame,
        high_updates_per_frame=cfg.optim.high_updates_per_frame,
        discriminator_updates_per_frame=cfg.optim.discriminator_updates_per_frame,
        batch_size=cfg.replay_buffer.batch_size,
        buffer_size=cfg.replay_buffer.size,
        eval_interval=cfg.eval.interval,
        eval_episodes=cfg.eval.episodes,
        eval_envs=cfg.eval.envs,
        checkpoint_interval=cfg.checkpoint.interval,
        agent=agent,
        her=HERConfig(**OmegaConf.to_container(cfg.her)),
    )
    train_cfg.validate()
    return train_cfg


class Loggers:
    """Sends scalars to every configured TorchRL logger (CSV files, wandb offline)."""

    def __init__(self, cfg: DictConfig, run_dir: Path) -> None:
        from torchrl.record.loggers import CSVLogger, WandbLogger

        name = cfg.logger.exp_name or f"{cfg.variant_name}_{cfg.env.task}_s{cfg.seed}"
        backends = list(cfg.logger.backends)
        unknown = set(backends) - {"csv", "wandb"}
        if unknown:
            raise ValueError(f"logger.backends: unknown {sorted(unknown)}; allowed: csv, wandb")
        self.loggers = []
        if "csv" in backends:
            # appends to the same files when a run is resumed
            self.loggers.append(CSVLogger(exp_name=name, log_dir=str(run_dir / "csv")))
        if "wandb" in backends:
            if cfg.logger.wandb_mode not in ("offline", "online"):
                raise ValueError(
                    f"logger.wandb_mode must be 'offline' or 'online', got {cfg.logger.wandb_mode!r}"
                )
            offline = cfg.logger.wandb_mode == "offline"
            if offline:
                os.environ["WANDB_MODE"] = "offline"
            self.loggers.append(
                WandbLogger(
                    exp_name=name,
                    offline=offline,
                    save_dir=str(run_dir),
                    project=cfg.logger.project,
                    config=OmegaConf.to_container(cfg, resolve=True),
                )
            )

    def __call__(self, metrics: dict[str, float], step: int) -> None:
        for logger in self.loggers:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=step)

    def close(self) -> None:
        for logger in self.loggers:
            exp = getattr(logger, "experiment", None)
            if hasattr(exp, "finish"):
                exp.finish()


def write_summary(run_dir: Path, variant: str, train_cfg: TrainConfig, result: dict) -> dict:
    """``summary.json`` (final figures) and ``curve.csv`` (success rate vs env steps) of a run."""
    summary = {
        "variant": variant,
        "task": train_cfg.task,
        "seed": train_cfg.seed,
        **result["final"],
        "evals": result["evals"],
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(run_dir / "curve.csv", "w") as f:
        f.write("variant,task,seed,frames,success_rate,return\n")
        for e in result["evals"]:
            f.write(f"{variant},{train_cfg.task},{train_cfg.seed},{e['frames']},"
                    f"{e['eval/success_rate']},{e['eval/return']}\n")
    return summary
