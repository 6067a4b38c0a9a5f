"""Factories for the training recipe: config -> library settings, loggers."""

from __future__ import annotations

import json
import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_has.agents.has import HASConfig
from torchrl_has.agents.hiro import HIROConfig
from torchrl_has.agents.moc import MOCConfig
from torchrl_has.agents.adinfo import AdInfoConfig
from torchrl_has.provenance import differing_settings, provenance
from torchrl_has.settings import ConfigError, describe, matches
from torchrl_has.train import HERConfig, TrainConfig
from torchrl_has.train.config import drop_retired


# recipe key -> TrainConfig field ("agent.", "her.", "hiro.", "moc." and "adinfo." for the nested settings): the one
# table that builds the library's settings and names them back in error messages
KEYS = {
    "env.task": "task",
    "seed": "seed",
    "algorithm": "algorithm",
    "action_repeat": "action_repeat",
    "collector.total_frames": "total_frames",
    "collector.frames_per_batch": "frames_per_batch",
    "env.num_envs": "num_envs",
    "env.reward": "reward",
    "env.max_episode_steps": "max_episode_steps",
    "collector.kind": "collector_kind",
    "collector.workers": "collector_workers",
    "collector.ray_address": "collector_ray_address",
    "collector.warmup_frames": "warmup_frames",
    "optim.low_updates_per_frame": "low_updates_per_frame",
    "optim.high_updates_per_frame": "high_updates_per_frame",
    "optim.discriminator_updates_per_frame": "discriminator_updates_per_frame",
    "replay_buffer.batch_size": "batch_size",
    "replay_buffer.size": "buffer_size",
    "eval.interval": "eval_interval",
    "eval.episodes": "eval_episodes",
    "eval.envs": "eval_envs",
    "checkpoint.interval": "checkpoint_interval",
    "scheduler.option_dim": "agent.option_dim",
    "scheduler.k": "agent.k",
    "scheduler.discrete": "agent.discrete",
    "scheduler.termination": "agent.termination",
    "scheduler.eta": "agent.eta",
    "scheduler.ell": "agent.ell",
    "scheduler.incentive_sign": "agent.incentive_sign",
    "scheduler.incentive_in_target": "agent.incentive_in_target",
    "scheduler.beta_temperature": "agent.beta_temperature",
    "scheduler.beta_scale": "agent.beta_scale",
    "scheduler.xi": "agent.xi",
    "scheduler.cut_segments": "agent.cut_segments",
    "eval.switch": "agent.eval_switch",
    "discriminator.input": "agent.discriminator_input",
    "discriminator.learn_std": "agent.discriminator_learn_std",
    "low_level.input": "agent.low_level_input",
    "low_level.action_scale": "agent.low_level_action_scale",
    "low_level.alpha": "agent.low_level_alpha",
    "low_level.skills": "agent.low_level_skills",
    "network.hidden": "agent.hidden",
    "optim.gamma_high": "agent.gamma_high",
    "optim.gamma_low": "agent.gamma_low",
    "optim.tau": "agent.tau",
    "optim.lr": "agent.lr",
    "optim.alpha_init": "agent.alpha_init",
    "optim.target_entropy": "agent.target_entropy",
    "her.enabled": "her.enabled",
    "her.ratio": "her.ratio",
    "her.strategy": "her.strategy",
    "hiro.c": "hiro.c",
    "hiro.subgoal_space": "hiro.subgoal_space",
    "hiro.subgoal_scale": "hiro.subgoal_scale",
    "hiro.correction": "hiro.correction",
    "hiro.candidates": "hiro.candidates",
    "hiro.actor_lr": "hiro.actor_lr",
    "hiro.critic_lr": "hiro.critic_lr",
    "hiro.critic_weight_decay": "hiro.critic_weight_decay",
    "hiro.gamma_low": "hiro.gamma_low",
    "hiro.gamma_high": "hiro.gamma_high",
    "hiro.policy_noise": "hiro.policy_noise",
    "hiro.noise_clip": "hiro.noise_clip",
    "hiro.exploration_low": "hiro.exploration_low",
    "hiro.exploration_high": "hiro.exploration_high",
    "hiro.adjacency": "hiro.adjacency",
    "hiro.adjacency_lambda": "hiro.adjacency_lambda",
    "hiro.margin_pos": "hiro.margin_pos",
    "hiro.margin_neg": "hiro.margin_neg",
    "hiro.adjacency_resolution": "hiro.adjacency_resolution",
    "hiro.adjacency_interval": "hiro.adjacency_interval",
    "hiro.adjacency_updates": "hiro.adjacency_updates",
    "hiro.adjacency_batch": "hiro.adjacency_batch",
    "hiro.adjacency_lr": "hiro.adjacency_lr",
    "hiro.adjacency_hidden": "hiro.adjacency_hidden",
    "hiro.adjacency_embedding": "hiro.adjacency_embedding",
    "moc.num_options": "moc.num_options",
    "moc.horizon": "moc.horizon",
    "moc.epochs": "moc.epochs",
    "moc.minibatch_size": "moc.minibatch_size",
    "moc.clip_epsilon": "moc.clip_epsilon",
    "moc.entropy_coeff": "moc.entropy_coeff",
    "moc.critic_coeff": "moc.critic_coeff",
    "moc.option_entropy_coeff": "moc.option_entropy_coeff",
    "moc.gamma": "moc.gamma",
    "moc.gae_lambda": "moc.gae_lambda",
    "moc.lr": "moc.lr",
    "moc.termination_lr": "moc.termination_lr",
    "moc.option_policy_lr": "moc.option_policy_lr",
    "moc.adam_eps": "moc.adam_eps",
    "moc.eta": "moc.eta",
    "moc.normalize_advantage": "moc.normalize_advantage",
    "moc.log_std_init": "moc.log_std_init",
    "adinfo.num_options": "adinfo.num_options",
    "adinfo.option_interval": "adinfo.option_interval",
    "adinfo.mi_weight": "adinfo.mi_weight",
    "adinfo.marginal_weight": "adinfo.marginal_weight",
    "adinfo.perturbation_weight": "adinfo.perturbation_weight",
    "adinfo.perturbation_scale": "adinfo.perturbation_scale",
    "adinfo.reconstruction_weight": "adinfo.reconstruction_weight",
    "adinfo.exploration_noise": "adinfo.exploration_noise",
    "adinfo.policy_noise": "adinfo.policy_noise",
    "adinfo.noise_clip": "adinfo.noise_clip",
    "adinfo.policy_delay": "adinfo.policy_delay",
    "adinfo.actor_lr": "adinfo.actor_lr",
    "adinfo.critic_lr": "adinfo.critic_lr",
    "adinfo.option_lr": "adinfo.option_lr",
    "adinfo.gamma": "adinfo.gamma",
    "adinfo.option_window": "adinfo.option_window",
}
# field -> the recipe key that sets it (T of Eq. 8 is the run's budget)
FIELD_KEYS = {field: key for key, field in KEYS.items()} | {"agent.total_steps": "collector.total_frames"}
# the recipe's own settings: key -> annotation
RECIPE_KEYS = {"variant_name": str, "resume": str | None, "logger.backends": list[str],
               "logger.wandb_mode": str, "logger.project": str, "logger.exp_name": str | None}


def _leaf_keys(cfg, prefix: str = "") -> list[str]:
    keys = []
    for key in cfg.keys():
        value = cfg._get_node(key)
        if OmegaConf.is_dict(value):
            keys += _leaf_keys(value, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys


def make_train_config(cfg: DictConfig) -> TrainConfig:
    """Maps the hydra config onto :class:`TrainConfig` and validates it before any work.

    Raises:
        ConfigError: naming the recipe key (``optim.lr``), the value and the type or range
            expected.
    """
    # a retired setting at the value the code now has (a run recorded before it went) is
    # dropped; at any other value it is refused by name
    cfg = OmegaConf.create(drop_retired(OmegaConf.to_container(cfg)))
    known = set(KEYS) | set(RECIPE_KEYS)
    for key in _leaf_keys(cfg):
        if key not in known and key.split(".")[0] not in ("defaults", "hydra"):  # e.g. a "+key=value" typo: it would be ignored silently
            raise ConfigError(key, OmegaConf.select(cfg, key),
                              "absent: it is not a setting of recipes/config.yaml")
    for key, hint in RECIPE_KEYS.items():
        value = OmegaConf.select(cfg, key, default=None)
        value = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        if key != "variant_name" or value is not None:
            if not matches(value, hint):
                raise ConfigError(key, value, describe(hint))
    values: dict[str, dict] = {"": {}, "agent": {}, "her": {}, "hiro": {}, "moc": {}, "adinfo": {}}
    for key, field in KEYS.items():
        value = OmegaConf.select(cfg, key)
        if OmegaConf.is_config(value):
            value = OmegaConf.to_container(value)
        if isinstance(value, list):
            value = tuple(value)
        group, _, name = field.rpartition(".")
        values[group][name] = value
    train_cfg = TrainConfig(**values[""], agent=HASConfig(**values["agent"],
                                                          total_steps=values[""]["total_frames"]),
                            her=HERConfig(**values["her"]), hiro=HIROConfig(**values["hiro"]),
                            moc=MOCConfig(**values["moc"]),
                            adinfo=AdInfoConfig(**values["adinfo"]))
    try:
        train_cfg.validate()
    except ConfigError as err:
        raise err.renamed(FIELD_KEYS) from None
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
        self.csv_dir = run_dir / "csv" / name / "scalars" if "csv" in backends else None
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

    def trim(self, step: int) -> None:
        """Drops the CSV rows logged after env step ``step`` (a resume from a checkpoint
        older than the run's last batch logs those steps again)."""
        if self.csv_dir is None or not self.csv_dir.exists():
            return
        for path in self.csv_dir.rglob("*.csv"):
            lines = path.read_text().splitlines(keepends=True)
            kept = [line for line in lines if _step_of(line) <= step]
            if len(kept) != len(lines):
                path.write_text("".join(kept))

    def __call__(self, metrics: dict[str, float], step: int) -> None:
        for logger in self.loggers:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=step)

    def close(self) -> None:
        for logger in self.loggers:
            exp = getattr(logger, "experiment", None)
            if hasattr(exp, "finish"):
                exp.finish()


def _step_of(line: str) -> float:
    try:
        return float(line.split(",", 1)[0])
    except ValueError:  # a header, or a torn last line: kept / dropped by the caller's rule
        return float("-inf") if line.strip() else float("inf")


def write_summary(run_dir: Path, variant: str, train_cfg: TrainConfig, result: dict) -> dict:
    """``summary.json`` (final figures, what they were measured on, and the settings that
    differ from the recipe's defaults, by recipe key) and ``curve.csv`` (success rate vs env
    steps) of a run."""
    info = provenance()
    differing = differing_settings(train_cfg, TrainConfig())
    info["settings_differing_from_defaults"] = {FIELD_KEYS.get(k, k): v for k, v in differing.items()}
    summary = {
        "variant": variant,
        "task": train_cfg.task,
        "seed": train_cfg.seed,
        **result["final"],
        "provenance": info,
        "evals": result["evals"],
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(run_dir / "curve.csv", "w") as f:
        f.write("variant,task,seed,frames,success_rate,return\n")
        for e in result["evals"]:
            f.write(f"{variant},{train_cfg.task},{train_cfg.seed},{e['frames']},"
                    f"{e['eval/success_rate']},{e['eval/return']}\n")
    return summary
