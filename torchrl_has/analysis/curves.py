"""Learning curves, the terminal-success table and option length over training (paper Figs. 4-6, Table 2).

Reads the run directories that ``recipes/train.py`` and ``recipes/sweep.py`` write:

* ``summary.json`` (finished runs): the evaluations ``evals`` = ``[{"frames",
  "eval/success_rate", "eval/option_length", ...}, ...]``;
* ``csv/<exp_name>/scalars/<metric>.csv`` (TorchRL ``CSVLogger``: one ``step,value`` line per
  log call, no header): read for the training option length ``has/option_length`` (one value per
  collector batch) and, for runs still in progress (no ``summary.json`` yet), for the
  evaluations themselves (``eval/*.csv``);
* ``.hydra/config.yaml``: variant, task, seed and settings when there is no ``summary.json``, and
  the intra-option step k drawn in the option-length figure.

Aggregation over seeds (``docs/DESIGN.md``, "The env and its metrics": mean and std over seeds):

* evaluations of different seeds need not sit at the same env steps (another
  ``frames_per_batch``, a resumed run, a run still going). The default ``align="interpolate"``
  puts every seed on one grid: the sorted union of all seeds' evaluation steps inside the range
  every seed covers (``[max of first steps, min of last steps]``; no extrapolation), each seed
  linearly interpolated. Where all seeds share their evaluation steps this is the identity.
  ``align="index"`` pairs the i-th evaluation of every seed instead (cut to the shortest run),
  placed at the seeds' mean env step;
* std is the sample standard deviation (``ddof=1``, as ``results.md`` reports it; 0 for one
  seed);
* training scalars (one value per batch, noisy) are averaged within ``bins`` equal bins of env
  steps per seed first, then over seeds.

The terminal success rate of a run is the mean over its last 10% of evaluations (at least one),
the figure ``Trainer.final_figures`` writes into ``summary.json``.

Example:
    >>> runs = load_runs("runs/sweeps/fetchreach_30k")            # doctest: +SKIP
    >>> plot_success_curves(runs, "success.png")                  # doctest: +SKIP
    >>> write_terminal_table(terminal_success_table(runs), "out")  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchrl_has.analysis._plot import save_figure
from torchrl_has.envs import TASKS

__all__ = [
    "PAPER_NAMES",
    "Curve",
    "RunLog",
    "aggregate_curves",
    "aggregate_scalars",
    "config_label",
    "display_name",
    "group_runs",
    "load_runs",
    "metric_curves",
    "plot_option_length",
    "plot_success_curves",
    "read_scalar_csv",
    "terminal_success",
    "terminal_success_table",
    "training_curves",
    "write_curves_csv",
    "write_terminal_table",
]

SUCCESS = "eval/success_rate"
EVAL_OPTION_LENGTH = "eval/option_length"
TRAIN_OPTION_LENGTH = "has/option_length"
TERMINAL_FRACTION = 0.1

# Legend names of the variants in recipes/variant/*.yaml, in the paper's order.
PAPER_NAMES: dict[str, str] = {
    "has": "HAS",
    "has_paper": "HAS (paper, literal)",
    "has_incentive": "HAS-incentive",
    "has_dynamic": "HAS-dynamic",
    "has_static": "HAS-static",
    "has_co": "HAS-CO",
    "hidio": "HIDIO",
    "hiro": "HIRO",
    "hrac": "HRAC",
    "moc": "MOC",
    "ppo": "PPO (MOC's control)",
    "adinfo": "adInfoHRL",
    "sac": "SAC",
    "sacr": "SACR",
    # beyond the paper
    "has_her": "HAS + HER",
    "sac_her": "SAC + HER",
    "has_fixed": "HAS, fixed skills",
}


@dataclass
class RunLog:
    """What one run directory recorded.

    Attributes:
        path: the run directory.
        variant: the variant name (``summary.json``'s ``variant``, or ``variant_name`` of the
            hydra config).
        task: the task name.
        seed: the run's seed.
        evals: the evaluations, in order: dicts with ``"frames"`` and ``"eval/..."`` entries.
        config: the resolved hydra config (``{}`` if the run has none).
        complete: ``True`` when the run wrote its ``summary.json``.
        label: the name runs are grouped under (the variant unless :func:`load_runs` is given
            a ``label`` function).
        settings_only: the run is a copy of a summary (``docs/results/``'s
            ``<variant>_s<seed>.json``): ``config`` holds only the settings its summary
            recorded (those that differed from the defaults, and the task's values), and
            there are no CSV logs.
    """

    path: Path
    variant: str
    task: str
    seed: int
    evals: list[dict]
    config: dict = field(default_factory=dict)
    complete: bool = True
    label: str = ""
    settings_only: bool = False

    def __post_init__(self) -> None:
        if not self.label:
            self.label = self.variant

    def eval_curve(self, key: str = SUCCESS) -> tuple[np.ndarray, np.ndarray]:
        """``(frames, values)`` of one evaluation metric, skipping evaluations without it."""
        rows = [(e["frames"], e[key]) for e in self.evals
                if key in e and e[key] is not None and not _isnan(e[key])]
        if not rows:
            return np.zeros(0), np.zeros(0)
        frames, values = zip(*rows)
        return np.asarray(frames, dtype=float), np.asarray(values, dtype=float)

    def scalar(self, name: str) -> np.ndarray:
        """A training scalar from the CSV logs as a ``[N, 2]`` array of (env step, value)."""
        files = sorted(self.path.glob(f"csv/*/scalars/{name}.csv"))
        if not files:
            return np.zeros((0, 2))
        # one experiment directory per run; a resumed run appends to the same files
        return read_scalar_csv(files[0])

    @property
    def k(self) -> int | None:
        """The intra-option step of the run's config, if known."""
        k = self.config.get("scheduler", {}).get("k")
        return int(k) if k is not None else None


def _isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)


def read_scalar_csv(path: str | Path) -> np.ndarray:
    """Reads a TorchRL ``CSVLogger`` scalar file (``step,value`` lines) into ``[N, 2]``.

    A resumed run logs again the steps after its last checkpoint: for a repeated step the
    last value wins. Rows come back sorted by step.

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "x.csv")
        >>> _ = open(p, "w").write("50,1.0\\n100,2.0\\n50,3.0\\n")
        >>> read_scalar_csv(p).tolist()
        [[50.0, 3.0], [100.0, 2.0]]
    """
    latest: dict[float, float] = {}
    with open(path) as f:
        for line in f:
            parts = line.strip().split(",")
            if len(parts) != 2:
                continue
            try:
                latest[float(parts[0])] = float(parts[1])
            except ValueError:  # a header or a torn last line of a run still writing
                continue
    if not latest:
        return np.zeros((0, 2))
    steps = sorted(latest)
    return np.array([[s, latest[s]] for s in steps], dtype=float)


def _read_yaml(path: Path) -> dict:
    import yaml

    try:
        return yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}


def _evals_from_csv(run_dir: Path) -> list[dict]:
    """The evaluations of a run from its ``eval/*.csv`` scalars, joined on the env step."""
    by_step: dict[float, dict] = defaultdict(dict)
    for path in sorted(run_dir.glob("csv/*/scalars/eval/*.csv")):
        key = f"eval/{path.stem}"
        for step, value in read_scalar_csv(path):
            by_step[step][key] = value
    return [{"frames": int(step), **by_step[step]} for step in sorted(by_step)
            if SUCCESS in by_step[step]]


def _run_dirs(root: Path) -> list[Path]:
    found = {p.parent for p in root.rglob("summary.json")}
    found |= {p.parent.parent for p in root.rglob(".hydra/config.yaml")}
    if (root / "summary.json").exists() or (root / ".hydra" / "config.yaml").exists():
        found.add(root)
    # a wandb run directory never holds either file; skip anything under one anyway
    return sorted(d for d in found if "wandb" not in d.relative_to(root).parts)


def load_runs(
    root: str | Path,
    *,
    label: Callable[[RunLog], str] | None = None,
    include_incomplete: bool = True,
) -> list[RunLog]:
    """Every run below ``root``: finished ones from ``summary.json``, others from their CSV logs.

    Args:
        root: a run directory or a directory holding run directories (a sweep), at any depth.
        label: names the group a run belongs to (default: its variant); e.g.
            ``config_label(["scheduler.option_dim"])`` for Table 2's ``HAS+dim=n`` rows.
        include_incomplete: also read runs without ``summary.json`` (still training, or
            stopped) from their ``csv/*/scalars/eval/*.csv`` files.

    Returns:
        The runs with at least one evaluation, sorted by (label, task, seed).

    Example:
        >>> runs = load_runs("runs/sweeps/fetchreach_30k")  # doctest: +SKIP
        >>> [(r.label, r.task, r.seed, len(r.evals)) for r in runs]  # doctest: +SKIP
        [('has', 'FetchReach', 0, 30), ('has', 'FetchReach', 1, 30)]
    """
    root = Path(root)
    runs = []
    for run_dir in _run_dirs(root):
        config = _read_yaml(run_dir / ".hydra" / "config.yaml")
        summary_path = run_dir / "summary.json"
        if summary_path.exists():
            summary = json.loads(summary_path.read_text())
            run = RunLog(run_dir, summary["variant"], summary["task"], int(summary["seed"]),
                         list(summary["evals"]), config, complete=True)
        elif include_incomplete and config:
            run = RunLog(run_dir, str(config.get("variant_name", "unknown")),
                         str(config.get("env", {}).get("task", "unknown")),
                         int(config.get("seed", 0)), _evals_from_csv(run_dir), config,
                         complete=False)
        else:
            continue
        runs.append(run)
    # copies of summaries under other names (docs/results/): only their recorded settings
    from torchrl_has.analysis.results import recorded_settings, summary_files
    from torchrl_has.train.config import _nest

    for path, summary in summary_files(root) if root.is_dir() else []:
        if path.name == "summary.json" or "wandb" in path.relative_to(root).parts:
            continue
        runs.append(RunLog(path, summary["variant"], summary["task"], int(summary["seed"]),
                           list(summary["evals"]), _nest(recorded_settings(summary)),
                           complete=True, settings_only=True))
    runs = [run for run in runs if run.evals]
    if label is not None:
        for run in runs:
            run.label = label(run)
    return sorted(runs, key=lambda r: (r.label, r.task, r.seed))


_HAS_ONLY = ("scheduler.", "low_level.", "discriminator.")


def config_label(keys: Sequence[str], *, names: dict[str, str] | None = None) -> Callable[[RunLog], str]:
    """A ``label`` for :func:`load_runs`: the variant plus config values, e.g. ``has+dim=2``.

    Args:
        keys: dotted paths into the run's hydra config.
        names: short names of the keys (default: ``scheduler.option_dim`` -> ``dim``,
            ``scheduler.k`` -> ``step``, else the last path component).

    Example:
        >>> run = RunLog(Path("."), "has", "FetchPush", 0, [], {"scheduler": {"option_dim": 2}})
        >>> config_label(["scheduler.option_dim"])(run)
        'has+dim=2'
    """
    short = {"scheduler.option_dim": "dim", "scheduler.k": "step"}
    short.update(names or {})

    from torchrl_has.train.config import algorithm_sections

    own_sections = set(algorithm_sections())

    def label(run: RunLog) -> str:
        parts = [run.variant]
        for key in keys:
            if run.config.get("algorithm") == "sac" and key.startswith(_HAS_ONLY):
                continue  # flat SAC has no options, skills or scheduler: no such setting
            if run.settings_only:
                # a summary copy records no section at its defaults: only the algorithm
                # tells whether the run has the section at all
                if run.config.get("algorithm", "has") != "has" and key.startswith(_HAS_ONLY):
                    continue
            elif key.split(".")[0] in own_sections and key.split(".")[0] not in run.config and run.config:
                continue  # another algorithm's section: the run has none
            value = run.config
            for part in key.split("."):
                value = value.get(part) if isinstance(value, dict) else None
            if value is None and run.settings_only:
                value = "default"
            parts.append(f"{short.get(key, key.rsplit('.', 1)[-1])}={value}")
        return "+".join(parts)

    return label


def group_runs(runs: Sequence[RunLog]) -> dict[tuple[str, str], list[RunLog]]:
    """Runs by (task, label)."""
    groups: dict[tuple[str, str], list[RunLog]] = defaultdict(list)
    for run in runs:
        groups[(run.task, run.label)].append(run)
    return dict(groups)


def _task_order(tasks: set[str]) -> list[str]:
    known = [t for t in TASKS if t in tasks]
    return known + sorted(tasks - set(known))


def _label_order(labels: set[str]) -> list[str]:
    def key(label: str) -> tuple[int, str]:
        base = label.split("+", 1)[0]
        order = list(PAPER_NAMES)
        return (order.index(base) if base in order else len(order), label)

    return sorted(labels, key=key)


def display_name(label: str) -> str:
    """The paper's name of a variant label (``has_incentive+dim=2`` -> ``HAS-incentive+dim=2``)."""
    base, sep, rest = label.partition("+")
    return PAPER_NAMES.get(base, base) + sep + rest


# --- aggregation over seeds -----------------------------------------------------------------
@dataclass
class Curve:
    """A metric over env steps, mean and std over seeds.

    Attributes:
        frames: ``[T]`` env steps.
        mean: ``[T]`` mean over seeds.
        std: ``[T]`` sample std over seeds (0 with one seed).
        values: ``[S, T]`` every seed's values on ``frames``.
    """

    frames: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    values: np.ndarray

    @property
    def n_seeds(self) -> int:
        return int(self.values.shape[0])


def _mean_std(values: np.ndarray, ddof: int) -> tuple[np.ndarray, np.ndarray]:
    mean = values.mean(axis=0)
    std = values.std(axis=0, ddof=ddof) if values.shape[0] > ddof else np.zeros_like(mean)
    return mean, std


def aggregate_curves(
    curves: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    align: str = "interpolate",
    ddof: int = 1,
) -> Curve:
    """Mean and std over seeds of per-seed ``(frames, values)`` curves.

    Args:
        curves: one ``(frames, values)`` pair per seed, frames increasing.
        align: ``"interpolate"`` (default: every seed linearly interpolated onto the union of
            all seeds' frames inside the range all of them cover) or ``"index"`` (the i-th
            point of every seed together, cut to the shortest, at the seeds' mean frames).
        ddof: delta degrees of freedom of the std (1: sample std).

    Returns:
        A :class:`Curve` (empty arrays when no seed has a point, or the seeds do not overlap).

    Example:
        >>> a = (np.array([0, 10, 20]), np.array([0.0, 0.5, 1.0]))
        >>> b = (np.array([0, 20]), np.array([0.0, 0.0]))
        >>> c = aggregate_curves([a, b])
        >>> c.frames.tolist(), c.mean.tolist()
        ([0.0, 10.0, 20.0], [0.0, 0.25, 0.5])
    """
    curves = [(np.asarray(f, dtype=float), np.asarray(v, dtype=float)) for f, v in curves]
    curves = [(f, v) for f, v in curves if len(f)]
    empty = Curve(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 0)))
    if not curves:
        return empty
    if align == "index":
        n = min(len(f) for f, _ in curves)
        frames = np.mean([f[:n] for f, _ in curves], axis=0)
        values = np.stack([v[:n] for _, v in curves])
    elif align == "interpolate":
        lo = max(f[0] for f, _ in curves)
        hi = min(f[-1] for f, _ in curves)
        if lo > hi:
            return empty
        grid = np.unique(np.concatenate([f for f, _ in curves]))
        frames = grid[(grid >= lo) & (grid <= hi)]
        values = np.stack([np.interp(frames, f, v) for f, v in curves])
    else:
        raise ValueError(f"align must be 'interpolate' or 'index', got {align!r}")
    mean, std = _mean_std(values, ddof)
    return Curve(frames, mean, std, values)


def aggregate_scalars(
    series: Sequence[np.ndarray], *, bins: int = 50, ddof: int = 1
) -> Curve:
    """Mean and std over seeds of noisy per-batch training scalars, binned over env steps.

    Each seed's ``[N, 2]`` (step, value) rows are averaged within ``bins`` equal bins spanning
    the steps every seed covers; a bin empty for some seed is dropped. ``frames`` are the
    bins' centres.

    Example:
        >>> s = np.array([[1, 1.0], [2, 3.0], [3, 5.0], [4, 7.0]])
        >>> aggregate_scalars([s], bins=2).mean.tolist()
        [2.0, 6.0]
    """
    series = [np.asarray(s, dtype=float).reshape(-1, 2) for s in series]
    series = [s for s in series if len(s)]
    empty = Curve(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 0)))
    if not series:
        return empty
    lo = max(s[0, 0] for s in series)
    hi = min(s[-1, 0] for s in series)
    if lo > hi:
        return empty
    if lo == hi:
        edges = np.array([lo, hi + 1.0])
    else:
        edges = np.linspace(lo, hi, bins + 1)
    per_seed = []
    for s in series:
        inside = (s[:, 0] >= lo) & (s[:, 0] <= hi)
        idx = np.clip(np.searchsorted(edges, s[inside, 0], side="right") - 1, 0, len(edges) - 2)
        sums = np.bincount(idx, weights=s[inside, 1], minlength=len(edges) - 1)
        counts = np.bincount(idx, minlength=len(edges) - 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            per_seed.append(sums / counts)
    values = np.stack(per_seed)
    keep = np.isfinite(values).all(axis=0)
    centres = 0.5 * (edges[:-1] + edges[1:])
    values = values[:, keep]
    mean, std = _mean_std(values, ddof)
    return Curve(centres[keep], mean, std, values)


def metric_curves(
    runs: Sequence[RunLog], key: str = SUCCESS, *, align: str = "interpolate", ddof: int = 1
) -> dict[tuple[str, str], Curve]:
    """One :class:`Curve` of an evaluation metric per (task, label), over the group's seeds."""
    out = {}
    for group, members in sorted(group_runs(runs).items()):
        curve = aggregate_curves([r.eval_curve(key) for r in members], align=align, ddof=ddof)
        if len(curve.frames):
            out[group] = curve
    return out


def training_curves(
    runs: Sequence[RunLog], name: str = TRAIN_OPTION_LENGTH, *, bins: int = 50, ddof: int = 1
) -> dict[tuple[str, str], Curve]:
    """One binned :class:`Curve` of a training scalar (CSV logs) per (task, label)."""
    out = {}
    for group, members in sorted(group_runs(runs).items()):
        curve = aggregate_scalars([r.scalar(name) for r in members], bins=bins, ddof=ddof)
        if len(curve.frames):
            out[group] = curve
    return out


def write_curves_csv(curves: dict[str, dict[tuple[str, str], Curve]], path: str | Path) -> Path:
    """Writes aggregated curves as rows ``metric, task, variant, frames, mean, std, seeds``.

    Args:
        curves: metric name -> the output of :func:`metric_curves` / :func:`training_curves`.
        path: the CSV file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["metric", "task", "variant", "frames", "mean", "std", "seeds"])
        for metric, groups in curves.items():
            for (task, label), c in groups.items():
                for x, m, s in zip(c.frames, c.mean, c.std):
                    writer.writerow([metric, task, label, f"{x:g}", f"{m:.6g}", f"{s:.6g}", c.n_seeds])
    return path


# --- Table 2: terminal success ---------------------------------------------------------------
def terminal_success(success_rates: Sequence[float], fraction: float = TERMINAL_FRACTION) -> float:
    """Mean over the last ``fraction`` of evaluations (at least one), as ``summary.json`` has it.

    Example:
        >>> terminal_success([0.0] * 18 + [0.5, 1.0])
        0.75
    """
    if not len(success_rates):
        return float("nan")
    tail = max(1, math.ceil(fraction * len(success_rates)))
    return float(np.mean(np.asarray(success_rates, dtype=float)[-tail:]))


def terminal_success_table(
    runs: Sequence[RunLog], *, fraction: float = TERMINAL_FRACTION, ddof: int = 1
) -> dict:
    """Table 2: rows variants (labels), columns tasks and their average.

    A cell is the terminal success rate (:func:`terminal_success`) averaged over the seeds;
    its std is over seeds. ``average`` is the mean over the tasks the variant was run on (a
    variant missing a task is averaged over fewer tasks; ``tasks_run`` says over how many).

    Returns:
        ``{"tasks": [...], "rows": [{"variant", "cells": {task: {"mean", "std", "seeds"}},
        "average", "tasks_run"}, ...]}``.

    Example:
        >>> runs = [RunLog(Path("."), "has", "FetchReach", s, [{"frames": 1, "eval/success_rate": v}])
        ...         for s, v in enumerate([0.5, 1.0])]
        >>> table = terminal_success_table(runs)
        >>> table["rows"][0]["cells"]["FetchReach"]["mean"], table["rows"][0]["average"]
        (0.75, 0.75)
    """
    groups = group_runs(runs)
    tasks = _task_order({t for t, _ in groups})
    rows = []
    for label in _label_order({v for _, v in groups}):
        cells = {}
        for task in tasks:
            members = groups.get((task, label))
            if not members:
                continue
            values = np.array([terminal_success(r.eval_curve(SUCCESS)[1], fraction) for r in members])
            std = float(values.std(ddof=ddof)) if len(values) > ddof else 0.0
            cells[task] = {"mean": float(values.mean()), "std": std, "seeds": len(values)}
        average = float(np.mean([c["mean"] for c in cells.values()])) if cells else float("nan")
        rows.append({"variant": label, "cells": cells, "average": average, "tasks_run": len(cells)})
    return {"tasks": tasks, "rows": rows}


def write_terminal_table(table: dict, out_dir: str | Path, stem: str = "terminal_success") -> dict[str, Path]:
    """Writes the Table-2 table as ``<stem>.csv`` and ``<stem>.md`` (best per column in bold).

    The CSV has, per task, ``<task>``, ``<task>_std`` and ``<task>_seeds`` columns, then
    ``average`` and ``tasks_run``; a task a variant was not run on is left empty.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks, rows = table["tasks"], table["rows"]
    paths = {"csv": out / f"{stem}.csv", "md": out / f"{stem}.md"}
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", *[f"{t}{s}" for t in tasks for s in ("", "_std", "_seeds")],
                         "average", "tasks_run"])
        for r in rows:
            cells = []
            for t in tasks:
                c = r["cells"].get(t)
                cells += [f"{c['mean']:.4f}", f"{c['std']:.4f}", c["seeds"]] if c else ["", "", ""]
            writer.writerow([r["variant"], *cells, f"{r['average']:.4f}", r["tasks_run"]])

    def best(values: list[float]) -> float:
        finite = [v for v in values if not math.isnan(v)]
        return max(finite) if finite else float("nan")

    best_task = {t: best([r["cells"][t]["mean"] for r in rows if t in r["cells"]]) for t in tasks}
    best_avg = best([r["average"] for r in rows])

    def fmt(value: float, std: float | None, is_best: bool) -> str:
        text = f"{value:.2f}" + (f" ± {std:.2f}" if std is not None else "")
        return f"**{text}**" if is_best and len(rows) > 1 else text

    lines = [
        "| variant | " + " | ".join(tasks) + " | average |",
        "|---|" + "---|" * (len(tasks) + 1),
    ]
    for r in rows:
        cells = []
        for t in tasks:
            c = r["cells"].get(t)
            cells.append(fmt(c["mean"], c["std"], c["mean"] == best_task[t]) if c else "–")
        avg = fmt(r["average"], None, r["average"] == best_avg)
        if r["tasks_run"] < len(tasks):
            avg += f" ({r['tasks_run']} of {len(tasks)} tasks)"
        lines.append(f"| {display_name(r['variant'])} | " + " | ".join(cells) + f" | {avg} |")
    seeds = sorted({c["seeds"] for r in rows for c in r["cells"].values()})
    lines += ["", f"Terminal success rate: mean over the last {TERMINAL_FRACTION:.0%} of evaluations "
              f"of each run, mean ± std over seeds ({', '.join(map(str, seeds))} per cell)."]
    paths["md"].write_text("\n".join(lines) + "\n")
    return paths


# --- figures -----------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on the training machines
    import matplotlib.pyplot as plt

    return plt


def _panel_grid(plt, n_panels: int, rows: int = 1, width: float = 4.0, height: float = 3.2):
    fig, axes = plt.subplots(rows, n_panels, figsize=(width * n_panels, height * rows),
                             squeeze=False, constrained_layout=True)
    return fig, axes


def _legends(axes) -> None:
    """One legend per panel when the labels are few and short; else a single one below
    the figure (labels of every panel, once each), where long ``--label-by`` labels do not
    squeeze the panels."""
    axes = [ax for ax in axes if ax.has_data()]
    entries = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    if not entries:
        return
    if len(entries) <= 4 and max(map(len, entries)) <= 30:
        for ax in axes:
            ax.legend(fontsize=8, loc="best")
    else:
        fig = axes[0].figure
        width, height = fig.get_size_inches()
        # about 0.065 in per character at 8 pt: the widest label fits
        fig.set_size_inches(max(width, 0.065 * max(map(len, entries)) + 0.6), height + 0.17 * len(entries))
        fig.legend(list(entries.values()), list(entries), fontsize=8, loc="outside lower center")


def _steps_axis(ax) -> None:
    from matplotlib.ticker import EngFormatter, MaxNLocator

    ax.set_xlabel("env steps")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 10k, not 10000 (labels collide)


def _draw_curve(ax, curve: Curve, label: str, color, bounds: tuple[float, float] | None = None) -> None:
    """``bounds``: the metric's range; the ± std band is clipped to it (a rate's band
    would otherwise reach past 1 where seeds split between 0 and 1)."""
    ax.plot(curve.frames, curve.mean, color=color, lw=1.6,
            label=f"{display_name(label)} ({curve.n_seeds} seed{'s' * (curve.n_seeds != 1)})")
    if curve.n_seeds > 1:
        low, high = curve.mean - curve.std, curve.mean + curve.std
        if bounds is not None:
            low, high = np.clip(low, *bounds), np.clip(high, *bounds)
        ax.fill_between(curve.frames, low, high, color=color, alpha=0.2, lw=0)
    elif len(curve.frames) == 1:
        ax.plot(curve.frames, curve.mean, "o", color=color)


def _colors(labels: Sequence[str]) -> dict[str, tuple]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {label: cmap(i % 10) for i, label in enumerate(labels)}


def plot_success_curves(
    runs: Sequence[RunLog],
    path: str | Path,
    *,
    align: str = "interpolate",
    title: str | None = None,
) -> Path:
    """Figs. 4/5: evaluation success rate vs env steps, one panel per task, a line per variant.

    Lines are the mean over seeds, bands ± one std (see the module docstring for how seeds
    with different evaluation steps are aligned).

    Example:
        >>> plot_success_curves(load_runs("runs/sweeps/reach"), "success.png")  # doctest: +SKIP
    """
    plt = _pyplot()
    curves = metric_curves(runs, SUCCESS, align=align)
    if not curves:
        raise ValueError("no run has an evaluation success rate to plot")
    tasks = _task_order({t for t, _ in curves})
    labels = _label_order({v for _, v in curves})
    colors = _colors(labels)
    fig, axes = _panel_grid(plt, len(tasks))
    for ax, task in zip(axes[0], tasks):
        for label in labels:
            if (task, label) in curves:
                _draw_curve(ax, curves[(task, label)], label, colors[label], bounds=(0.0, 1.0))
        ax.set_title(task)
        _steps_axis(ax)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    _legends(axes.flat)
    axes[0][0].set_ylabel("success rate")
    if title:
        fig.suptitle(title)
    return save_figure(fig, plt, path, dpi=120)


def plot_option_length(
    runs: Sequence[RunLog],
    path: str | Path,
    *,
    align: str = "interpolate",
    bins: int = 50,
    title: str | None = None,
) -> Path:
    """Fig. 6: option length vs env steps per variant, mean ± std over seeds, a panel per task.

    Top row: the evaluation option length (``eval/option_length``, measured on the
    deterministic evaluation episodes: the paper's Fig. 6). Bottom row, where the CSV logs
    hold it: the training option length (``has/option_length``, per collector batch, binned).
    A dashed line marks the intra-option step k (an option that is never kept runs k steps).
    Variants without options (flat SAC) are left out.

    Raises:
        ValueError: when no run has an option length.
    """
    plt = _pyplot()
    eval_curves = metric_curves(runs, EVAL_OPTION_LENGTH, align=align)
    train_curves = training_curves(runs, TRAIN_OPTION_LENGTH, bins=bins)
    if not eval_curves and not train_curves:
        raise ValueError("no run has an option length (flat SAC runs have none)")
    tasks = _task_order({t for t, _ in eval_curves} | {t for t, _ in train_curves})
    labels = _label_order({v for _, v in eval_curves} | {v for _, v in train_curves})
    colors = _colors(labels)
    rows = [("evaluation", eval_curves)] + ([("training", train_curves)] if train_curves else [])
    fig, axes = _panel_grid(plt, len(tasks), rows=len(rows))
    ks = {(r.task, r.label): r.k for r in runs}
    for row, (what, curves) in enumerate(rows):
        for ax, task in zip(axes[row], tasks):
            task_ks = set()
            for label in labels:
                if (task, label) in curves:
                    _draw_curve(ax, curves[(task, label)], label, colors[label])
                    if ks.get((task, label)):
                        task_ks.add(ks[(task, label)])
            for k in sorted(task_ks):
                ax.axhline(k, color="grey", ls="--", lw=1)
                ax.annotate(f"k = {k}", (0.99, k), xycoords=("axes fraction", "data"),
                            ha="right", va="bottom", fontsize=8, color="grey")
            ax.set_title(f"{task} ({what})")
            _steps_axis(ax)
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
        axes[row][0].set_ylabel(f"option length ({what})")
    _legends(axes.flat)
    if title:
        fig.suptitle(title)
    return save_figure(fig, plt, path, dpi=120)
