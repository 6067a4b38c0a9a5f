"""recipes/train.py and recipes/sweep.py as a user runs them: a stop by signal, a resume of
the run's own settings, refused overrides and unreadable checkpoints (in subprocesses)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from torchrl_has.checkpoint import CHECKPOINT, PREVIOUS_CHECKPOINT
from torchrl_has.runlock import LOCK_FILE

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ROOT / "recipes" / "train.py"
sys.path.insert(0, str(ROOT / "recipes"))
import sweep  # noqa: E402

# flat SAC on the toy, small and slow enough per step to be stopped part-way
RUN = ["variant=sac", "env.task=PointMass", "seed=1", "logger.backends=[csv]",
       "collector.total_frames=100000", "collector.frames_per_batch=12", "env.num_envs=2",
       "collector.warmup_frames=24", "replay_buffer.batch_size=8", "replay_buffer.size=1000",
       "network.hidden=[8]", "eval.interval=2", "eval.episodes=2", "eval.envs=2",
       "checkpoint.interval=2"]


def _env() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def _train(args, cwd, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TRAIN), *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=300, **kwargs)


def _tree(path: Path) -> dict[str, str]:
    """The run's files and their digests (the lock's record of its last holder aside)."""
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file() and p.name != LOCK_FILE}


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A sac run stopped by SIGINT after its first logged batches: (cwd, run dir, exit code)."""
    cwd = tmp_path_factory.mktemp("cwd")
    run_dir = cwd / "X"
    proc = subprocess.Popen([sys.executable, str(TRAIN), *RUN, f"hydra.run.dir={run_dir}"],
                            cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    # the handler is installed once batches are logged: wait for a checkpoint to exist
    deadline = time.time() + 240
    while not (run_dir / PREVIOUS_CHECKPOINT).exists() and proc.poll() is None:
        assert time.time() < deadline, "the run wrote no checkpoint"
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    return cwd, run_dir, proc.returncode, out


def test_a_run_stopped_by_sigint_exits_130_with_its_checkpoint(stopped_run):
    _, run_dir, code, out = stopped_run
    assert code == 130, out
    assert "continue with: python recipes/train.py resume=" in out
    assert (run_dir / CHECKPOINT).exists()


def test_a_resumed_sac_run_stays_the_sac_run_it_was(stopped_run, tmp_path):
    cwd, run_dir, _, _ = stopped_run
    work = tmp_path / "X"
    subprocess.run(["cp", "-r", str(run_dir), str(work)], check=True)
    frames = torch.load(work / CHECKPOINT, weights_only=True)["frames"]
    saved_config = (work / ".hydra" / "config.yaml").read_bytes()
    # an extension, and a checkpoint interval longer than it: only the final checkpoint is
    # written, so the one the resume loaded becomes the previous
    result = _train([f"resume={work}", f"collector.total_frames={frames + 36}", "checkpoint.interval=1000"],
                    cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((work / "summary.json").read_text())
    assert (summary["variant"], summary["task"], summary["seed"]) == ("sac", "PointMass", 1)
    assert summary["frames"] == frames + 36
    assert summary["since_resume"]["from_frame"] == frames and summary["since_resume"]["frames"] == 36
    assert torch.load(work / PREVIOUS_CHECKPOINT, weights_only=True)["frames"] == frames
    assert summary["wall_clock_s"] > summary["since_resume"]["wall_clock_s"]
    assert "sac on PointMass, seed 1" in result.stdout
    # the run's own logging: its CSV folder, no wandb; no new run directory; config kept
    assert [p.name for p in (work / "csv").iterdir()] == ["sac_PointMass_s1"]
    assert not (work / "wandb").exists()
    assert not (tmp_path / "runs").exists()
    assert (work / ".hydra" / "config.yaml").read_bytes() == saved_config
    # the CSV holds each env step once
    steps = [line.split(",")[0] for line in
             (work / "csv" / "sac_PointMass_s1" / "scalars" / "train" / "goal_visit_rate.csv").read_text().split()]
    assert len(steps) == len(set(steps))


# the sections of the checkpoint config before the settings were nested (LEGACY_FIELDS)
KEPT_OLD_SECTIONS = ("agent", "her", "hiro", "moc", "adinfo")


def _as_written_before_the_sections(run_dir: Path) -> None:
    """Rewrites ``run_dir``'s checkpoint and ``.hydra/config.yaml`` in the form the code up
    to commit a82926a wrote them: the flat checkpoint config (version 1, T as
    agent.total_steps), every algorithm's sections in the config file, the retired settings
    at the values they held."""
    import yaml

    from torchrl_has.checkpoint import read_checkpoint, save_checkpoint
    from torchrl_has.train.config import LEGACY_FIELDS, RETIRED, algorithm_sections

    def flat(d, prefix=""):
        out = {}
        for key, value in d.items():
            out.update(flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
        return out

    def nest(items):
        out = {}
        for key, value in items.items():
            *parents, leaf = key.split(".")
            node = out
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        return out

    state = read_checkpoint(run_dir / CHECKPOINT)
    old = {new: old for old, new in LEGACY_FIELDS.items()}
    config = {old.get(k, k): v for k, v in flat(state["config"]).items() if k not in algorithm_sections()}
    # settings added since then lived in sections that form did not have: absent there
    config = {k: v for k, v in config.items() if "." not in k or k.split(".")[0] in KEPT_OLD_SECTIONS}
    config["agent.total_steps"] = state.pop("horizon")
    config.update({r.field: r.value for r in RETIRED.values()})
    state["config"], state["version"] = nest(config), 1
    for name in (PREVIOUS_CHECKPOINT, CHECKPOINT):
        save_checkpoint(state, run_dir)  # both files of the old form
    path = run_dir / ".hydra" / "config.yaml"
    saved = yaml.safe_load(path.read_text())
    saved.update({"algorithm": saved.get("algorithm", "sac"), "scheduler": {"k": 3, "eta": 1.0},
                  "hiro": {"c": 10}, "moc": {"horizon": 2048}})
    saved = nest({**flat(saved), **{key: r.value for key, r in RETIRED.items()}})
    path.write_text(yaml.safe_dump(saved))


def test_a_run_directory_written_by_older_code_resumes(stopped_run, tmp_path):
    """In the form of commit a82926a's code, and lacking keys of settings added since: the
    resume must not read a missing key as None (it stopped a 200k FetchPush run's resume)."""
    import yaml

    _, run_dir, _, _ = stopped_run
    work = tmp_path / "X"
    subprocess.run(["cp", "-r", str(run_dir), str(work)], check=True)
    _as_written_before_the_sections(work)
    assert torch.load(work / CHECKPOINT, weights_only=True)["version"] == 1
    config = work / ".hydra" / "config.yaml"
    saved = yaml.safe_load(config.read_text())
    for group, key in (("collector", "kind"), ("collector", "workers"), ("eval", "switch")):
        del saved[group][key]
    config.write_text(yaml.safe_dump(saved))
    frames = torch.load(work / CHECKPOINT, weights_only=True)["frames"]
    result = _train([f"resume={work}", f"collector.total_frames={frames + 12}"], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((work / "summary.json").read_text())
    assert (summary["variant"], summary["frames"]) == ("sac", frames + 12)
    assert summary["provenance"]["settings_differing_from_defaults"]["algorithm"] == "sac"
    # a retired setting recorded at another value: refused by name, nothing touched
    work2 = tmp_path / "Y"
    subprocess.run(["cp", "-r", str(run_dir), str(work2)], check=True)
    config = work2 / ".hydra" / "config.yaml"
    config.write_text(config.read_text() + "action_repeat_past_end: false\n")
    before = _tree(work2)
    result = _train([f"resume={work2}"], cwd=tmp_path)
    assert result.returncode == 2
    assert ("error: action_repeat_past_end must be absent or true: it was retired after commit a82926a"
            in result.stderr)
    assert _tree(work2) == before


def test_an_override_a_resume_may_not_change_is_refused_by_name(stopped_run):
    _, run_dir, _, _ = stopped_run
    before = _tree(run_dir)
    result = _train([f"resume={run_dir}", "seed=3"], cwd=run_dir.parent)
    assert result.returncode == 2
    assert "error: seed must be unchanged on a resume" in result.stderr
    assert "got 'seed=3'" in result.stderr
    assert _tree(run_dir) == before


def test_a_resume_with_no_readable_checkpoint_says_so_and_touches_nothing(stopped_run, tmp_path):
    _, run_dir, _, _ = stopped_run
    work = tmp_path / "X"
    subprocess.run(["cp", "-r", str(run_dir), str(work)], check=True)
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        os.truncate(work / name, (work / name).stat().st_size // 2)
    before = _tree(work)
    result = _train([f"resume={work}"], cwd=tmp_path)
    assert result.returncode == 2
    assert "error: no readable checkpoint in" in result.stderr
    assert "damaged or incomplete" in result.stderr
    assert _tree(work) == before


def test_a_mistyped_setting_exits_2_naming_it(tmp_path):
    result = _train(["optim.lr=abc", "env.task=PointMass"], cwd=tmp_path)
    assert result.returncode == 2
    assert "error: optim.lr must be a number (float), got 'abc'" in result.stderr


def test_the_sweep_reports_stopped_runs_as_stopped_and_resumable(tmp_path, capsys):
    codes = {"ok": 0, "int": 130, "term": 143, "bad": 1}
    pending = [(tmp_path / name, [sys.executable, "-c", f"raise SystemExit({code})"])
               for name, code in codes.items()]
    stopped, failed = [], []
    sweep._run_all(pending, [], stopped, failed, jobs=2)
    assert sorted(p.name for p in stopped) == ["int", "term"]
    assert [p.name for p in failed] == ["bad"]
    out = capsys.readouterr().out
    assert "finished: " in out and "stopped (130), resumable" in out and "FAILED (1)" in out


def test_the_ray_sweep_sorts_its_runs_as_the_process_pool_does(tmp_path, capsys):
    pytest.importorskip("ray")
    codes = {"ok": 0, "int": 130, "term": 143, "bad": 1}
    pending = [(tmp_path / name, [sys.executable, "-c", f"print('run {name}'); raise SystemExit({code})"])
               for name, code in codes.items()]
    stopped, failed = [], []
    sweep._run_ray(pending, stopped, failed, address=None, jobs=2, cpus_per_run=1)
    assert sorted(p.name for p in stopped) == ["int", "term"]
    assert [p.name for p in failed] == ["bad"]
    assert (tmp_path / "ok" / "stdout.log").read_text() == "run ok\n"  # the run's output, in its log
    out = capsys.readouterr().out
    assert "ray: 2 CPUs, 1 per run" in out and "finished: " in out and "FAILED (1)" in out


@pytest.mark.parametrize("argv, message", [
    (["--engine", "process", "--address", "auto"], "--address needs --engine ray"),
    (["--tasks", "FetchReach", "env.task=FetchPush"], "give the tasks with --tasks or env.task"),
    (["--cpus-per-run", "0"], "--cpus-per-run must be > 0"),
])
def test_the_sweep_refuses_contradicting_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--out", "unused", *argv])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_task_grid_gives_each_task_its_own_directory(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(sweep, "_run_all", lambda pending, *rest: seen.extend(pending))
    assert sweep.main(["--engine", "process", "--variants", "has", "--seeds", "0,1", "--tasks",
                       "PointMass,FetchReach", "--out", str(tmp_path), "collector.total_frames=10"]) == 0
    dirs = sorted(str(d.relative_to(tmp_path)) for d, _ in seen)
    assert dirs == ["FetchReach/has_s0", "FetchReach/has_s1", "PointMass/has_s0", "PointMass/has_s1"]
    for run_dir, cmd in seen:
        assert f"env.task={run_dir.parent.name}" in cmd and "collector.total_frames=10" in cmd


def test_a_cancelled_ray_task_passes_the_interrupt_to_its_run(tmp_path):
    pytest.importorskip("ray")
    # a "run" that stops on SIGINT with train.py's code for it, and never on its own
    script = ("import signal, sys, time\n"
              "signal.signal(signal.SIGINT, lambda *a: sys.exit(130))\n"
              "print('started', flush=True)\n"
              "while True: time.sleep(0.1)\n")
    # the sweep's side in a fresh interpreter, its Ray started as the sweep starts it:
    # SIGINT handled even where the suite runs as a shell's background job (SIGINT ignored,
    # inherited by Ray's workers: the cancel never arrived), workers at nice 0, 127.0.0.1
    driver = f"""
import sys, time
import ray
sys.path.insert(0, {str(ROOT / "recipes")!r})
import sweep
from torchrl_has.collectors import ray_workers_at_full_priority
sweep.sigint_not_ignored()
ray_workers_at_full_priority()
ray.init(num_cpus=1, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False)
try:
    ray.cloudpickle.register_pickle_by_value(sweep)
    task = ray.remote(num_cpus=1, max_retries=0)(sweep.run_one)
    ref = task.remote({str(tmp_path / "run")!r}, [sys.executable, "-c", {script!r}])
    log = {str(tmp_path / "run" / "stdout.log")!r}
    deadline = time.time() + 120
    import os
    while not (os.path.exists(log) and "started" in open(log).read()):
        assert time.time() < deadline, "the run did not start"
        time.sleep(0.2)
    ray.cancel(ref)
    print("exit code", ray.get(ref, timeout=60))
finally:
    ray.shutdown()
"""
    out = subprocess.run([sys.executable, "-c", driver], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "exit code 130" in out.stdout
