"""The training recipe's settings and loggers: the settings dataclasses registered with hydra,
the composed config -> those settings, CSV and wandb logging, the run's summary."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_has.agents import ALGORITHMS
from torchrl_has.provenance import differing_settings, provenance
from torchrl_has.settings import ConfigError, from_dict
from torchrl_has.train import TrainConfig
from torchrl_has.train.config import algorithm_sections, drop_foreign, drop_retired

LOGGER_BACKENDS = ("csv", "wandb")


@dataclass
class LoggerConfig:
    """Attributes:
        backends: any of ``csv`` (TorchRL's CSVLogger: ``csv/<exp_name>/scalars``) and
            ``wandb`` (a wandb run in the run directory).
        wandb_mode: ``offline`` (no server or account needed) or ``online`` (synced).
        project: the wandb project.
        exp_name: the run's name in both (``None``: ``<variant>_<task>_s<seed>``).
    """

    backends: list[str] = field(default_factory=lambda: list(LOGGER_BACKENDS))
    wandb_mode: Literal["offline", "online"] = "offline"
    project: str = "torchrl_has"
    exp_name: str | None = None


@dataclass
class RecipeConfig(TrainConfig):
    """``recipes/train.py``'s settings: a :class:`~torchrl_has.train.TrainConfig` and the
    recipe's own.

    Attributes:
        variant_name: the variant's name (``recipes/variant/<name>.yaml`` sets it), which
            labels the run.
        resume: a run directory: continue that run from its checkpoint.
        logger: where the scalars go (:class:`LoggerConfig`).
    """

    variant_name: str | None = None
    resume: str | None = None
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    def validate(self) -> None:
        super().validate()
        unknown = sorted(set(self.logger.backends) - set(LOGGER_BACKENDS))
        if unknown:
            raise ConfigError("logger.backends", list(self.logger.backends), f"a list of {LOGGER_BACKENDS} "
                              f"({unknown} are none of them)")

    def train_config(self) -> TrainConfig:
        """The library's part: what the run trains."""
        return TrainConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(TrainConfig)})


def _plain(value):
    """Settings as hydra holds them (tuples as lists)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def register_configs() -> None:
    """The settings dataclasses as hydra configs (the ConfigStore), so that ``config.yaml``
    holds no value of its own: ``settings``, every shared section and the recipe's own at
    their defaults; and the group ``algorithm``, one option per registered algorithm with
    its ``algorithm`` and its own sections (HAS's ``scheduler``, ``low_level`` and
    ``discriminator``; ``hiro``, ``moc``, ``adinfo``), which a variant loads with
    ``defaults: [/algorithm: NAME]``. A run holds only its algorithm's sections: an override
    of another's (``hiro.c=5`` on a HAS run) is refused by hydra, and ``+hiro.c=5`` by
    :func:`load_config`."""
    store = ConfigStore.instance()
    own = set(algorithm_sections()) | {"algorithm"}
    settings = {k: v for k, v in dataclasses.asdict(RecipeConfig()).items() if k not in own}
    store.store(name="settings", node=_plain(settings))
    for name, entry in ALGORITHMS.items():
        node = {"algorithm": name, **{key: dataclasses.asdict(cls()) for key, cls in entry.sections.items()}}
        store.store(group="algorithm", name=name, package="_global_", node=_plain(node))


register_configs()


def load_config(cfg: DictConfig, *, recorded: bool = False) -> RecipeConfig:
    """The hydra config as the recipe's settings, validated before any work.

    ``recorded``: ``cfg`` is a run directory's own ``.hydra/config.yaml``, which the code of
    its day wrote: the sections of other algorithms it holds (every run held all of them
    before each algorithm's sections were its own) are dropped, as are retired settings at
    the value that behaves as the code does now; settings added since take their defaults.

    Raises:
        ConfigError: naming the recipe key (``optim.lr``), the value and the type or range
            expected; a key that is no setting; a retired setting at another value.
    """
    values = OmegaConf.to_container(cfg, resolve=True)
    values = drop_retired(values)
    if recorded:
        values = drop_foreign(values)
    config = from_dict(RecipeConfig, values, unknown="absent: it is not a setting of recipes/config.yaml")
    config.validate()
    return config


class Loggers:
    """Sends scalars to every configured TorchRL logger (CSV files, wandb offline)."""

    def __init__(self, cfg: RecipeConfig, run_dir: Path) -> None:
        from torchrl.record.loggers import CSVLogger, WandbLogger

        name = cfg.logger.exp_name or f"{cfg.variant_name}_{cfg.env.task}_s{cfg.seed}"
        backends = list(cfg.logger.backends)
        self.loggers = []
        self.csv_dir = run_dir / "csv" / name / "scalars" if "csv" in backends else None
        if "csv" in backends:
            # appends to the same files when a run is resumed
            self.loggers.append(CSVLogger(exp_name=name, log_dir=str(run_dir / "csv")))
        if "wandb" in backends:
            offline = cfg.logger.wandb_mode == "offline"
            if offline:
                os.environ["WANDB_MODE"] = "offline"
            self.loggers.append(
                WandbLogger(
                    exp_name=name,
                    offline=offline,
                    save_dir=str(run_dir),
                    project=cfg.logger.project,
                    config=_plain(dataclasses.asdict(cfg)),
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
    # against the defaults of the run's algorithm's own sections, and the default algorithm;
    # a setting whose default depends on the task, against its task's value (an explicit
    # low_level.action_scale=1.0 on the maze is the default there)
    defaults = TrainConfig(algorithm=train_cfg.algorithm)
    differing = {
        **differing_settings(train_cfg.env, defaults.env, prefix="env."),
        **differing_settings(train_cfg.resolved(), dataclasses.replace(defaults, env=train_cfg.env).resolved()),
    }
    if train_cfg.algorithm != TrainConfig.algorithm:
        differing = {"algorithm": train_cfg.algorithm, **differing}
    info["settings_differing_from_defaults"] = differing
    # recorded even at the task's default, so that runs from before and after a change of
    # such a default are told apart by the value they used (analysis.results groups by it)
    info["task_settings"] = train_cfg.task_settings()
    summary = {
        "variant": variant,
        "task": train_cfg.env.task,
        "seed": train_cfg.seed,
        **result["final"],
        "provenance": info,
        "evals": result["evals"],
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(run_dir / "curve.csv", "w") as f:
        f.write("variant,task,seed,frames,success_rate,return\n")
        for e in result["evals"]:
            f.write(f"{variant},{train_cfg.env.task},{train_cfg.seed},{e['frames']},"
                    f"{e['eval/success_rate']},{e['eval/return']}\n")
    return summary
