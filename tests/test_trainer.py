"""The training loop: every variant trains, seeded runs repeat, checkpoints resume exactly."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import signal
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_has.agents.has import HASConfig
from torchrl_has.agents.hiro import HIROConfig
from torchrl_has.settings import replace_settings
from torchrl_has.train import CHECKPOINT, Trainer, TrainConfig, TrainingDiverged, TrainingStopped, train

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from utils import load_config  # noqa: E402

VARIANTS = sorted(p.stem for p in (ROOT / "recipes" / "variant").glob("*.yaml"))
# HIRO / HRAC: short segments, and psi trained within the tiny budget
HIRO_TINY = ["hiro.c=3", "hiro.adjacency_interval=48", "hiro.adjacency_updates=5", "hiro.adjacency_batch=8"]
# MOC: PPO batches within the tiny budget
MOC_TINY = ["moc.horizon=24", "moc.minibatch_size=8", "moc.epochs=1"]
TINY = [
    "env.task=PointMass",
    "env.num_envs=2",
    "collector.total_frames=96",
    "collector.frames_per_batch=12",
    "collector.warmup_frames=24",
    "replay_buffer.batch_size=8",
    "replay_buffer.size=1000",
    "optim.high_updates_per_frame=1.0",
    "optim.discriminator_updates_per_frame=0.5",
    "network.hidden=[8]",
    "eval.interval=4",
    "eval.episodes=2",
    "eval.envs=2",
    "checkpoint.interval=0",
]


def recipe_config(*overrides: str) -> TrainConfig:
    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        return load_config(compose("config", overrides=list(overrides))).train_config()


def _learner_params(trainer: Trainer) -> dict[str, list[torch.Tensor]]:
    agent = trainer.agent
    if trainer.cfg.algorithm == "sac":
        return {"sac": list(agent.loss.parameters())}
    if trainer.cfg.algorithm == "adinfo":
        return {"low": list(agent.td3.parameters()), "high": list(agent.option_network.parameters())}
    if trainer.cfg.algorithm == "ppo":
        return {"ppo": [*agent.gaussian.parameters(), *agent.value.parameters()]}
    if trainer.cfg.algorithm == "moc":
        return {"moc": [*agent.gaussians.parameters(), *agent.q_critic.parameters()],
                "termination": list(agent.termination_network.parameters()),
                "option_policy": list(agent.option_policy.parameters())}
    if trainer.cfg.algorithm == "hiro":
        groups = {"low": list(agent.low_loss.parameters()), "high": list(agent.high_loss.parameters())}
        if agent.adjacency_net is not None:
            groups["adjacency"] = list(agent.adjacency_net.parameters())
        return groups
    if agent.fixed_skills:
        return {"high": list(agent.high_loss.parameters())}
    groups = {
        "low": list(agent.low_loss.parameters()),
        "high": list(agent.high_loss.parameters()),
        "discriminator": list(agent.discriminator.parameters()),
    }
    if agent.termination_loss is not None:
        groups["termination"] = list(agent.termination_network.parameters())
    return groups


def test_the_paper_variants_are_all_there():
    assert set(VARIANTS) >= {"has", "has_incentive", "has_dynamic", "hidio", "has_static",
                             "has_co", "sac", "sacr"}


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_trains_each_learner(variant):
    # has_fixed: PointMass's action is 2-D, so are its options
    extra = {"hiro": HIRO_TINY, "hrac": HIRO_TINY, "moc": MOC_TINY, "ppo": MOC_TINY,
             "has_fixed": ["scheduler.option_dim=2"]}.get(variant, [])
    cfg = recipe_config(f"variant={variant}", *TINY, *extra)
    trainer = Trainer(cfg)
    before = {k: [p.detach().clone() for p in v] for k, v in _learner_params(trainer).items()}
    try:
        result = trainer.run()
    finally:
        trainer.close()
    for name, n in result["final"]["updates"].items():
        assert n > 0, f"{variant}: learner {name} never updated"
    for name, params in _learner_params(trainer).items():
        changed = any(not torch.equal(a, b) for a, b in zip(before[name], params))
        assert changed, f"{variant}: {name}'s parameters did not change"
    assert result["evals"] and 0.0 <= result["final"]["final_success_rate"] <= 1.0


def test_variant_settings_reach_the_config():
    assert recipe_config("variant=has_incentive").scheduler.eta == 0.0
    assert recipe_config("variant=has_dynamic").scheduler.termination == "always"
    hidio = recipe_config("variant=hidio")
    assert (hidio.scheduler.termination, hidio.discriminator.input) == ("always", "state_action")
    assert recipe_config("variant=has_static").scheduler.k == 1
    fixed = recipe_config("variant=has_fixed")
    assert (fixed.low_level.skills, fixed.low_level.action_scale, fixed.scheduler.termination) == (
        "fixed", 1.0, "adaptive")
    co = recipe_config("variant=has_co").scheduler
    assert co.discrete and co.termination == "learned"
    sacr = recipe_config("variant=sacr")
    assert (sacr.algorithm, sacr.action_repeat, sacr.scheduler) == ("sac", 3, None)
    assert recipe_config("scheduler.option_dim=2", "scheduler.k=5").scheduler.option_dim == 2
    assert recipe_config("variant=has_her").her.enabled
    sac_her = recipe_config("variant=sac_her")
    assert sac_her.algorithm == "sac" and sac_her.her.enabled
    assert recipe_config("her.ratio=0.5").her.share == 0.5


@pytest.mark.parametrize("variant", ["has", "has_incentive", "has_dynamic", "hidio", "has_static",
                                     "has_co", "sac", "sacr", "hiro", "hrac", "moc", "adinfo", "ppo"])
def test_the_paper_variants_do_not_relabel(variant):
    assert not recipe_config(f"variant={variant}").her.enabled


def _metrics_without_time(log):
    return [(step, {k: v for k, v in m.items() if not k.startswith("time/")}) for step, m in log]


def _tiny_has(**overrides) -> TrainConfig:
    return dataclasses.replace(recipe_config(*TINY, "collector.total_frames=144"), **overrides)


def test_two_seeded_runs_give_identical_metrics():
    logs = []
    for _ in range(2):
        log = []
        train(_tiny_has(), log_metrics=lambda m, s, log=log: log.append((s, dict(m))))
        logs.append(_metrics_without_time(log))
    assert logs[0] == logs[1]
    other = []
    train(_tiny_has(seed=1), log_metrics=lambda m, s: other.append((s, dict(m))))
    assert _metrics_without_time(other) != logs[0]


@pytest.mark.parametrize("variant", [
    "has", "sac", "has_her", "sac_her",
    # goal-free skills and the scale-free switch: the gap scale's running mean resumes too
    "has low_level.input=state scheduler.beta_scale=q_gap",
    # anchored skills: the env carries the option's origin through the checkpoint
    "has discriminator.input=displacement",
    # the goal transition in the env, and HRAC's adjacency memory and psi
    "hiro " + " ".join(HIRO_TINY),
    "hrac " + " ".join(HIRO_TINY),
    # an on-policy learner: its half-gathered PPO batch is in the checkpoint
    "moc " + " ".join(MOC_TINY),
    "adinfo",
    # fixed skills: the high level alone is checkpointed
    "has_fixed scheduler.option_dim=2",
])
def test_ctrl_c_then_resume_equals_an_uninterrupted_run(tmp_path, variant):
    name, *extra = variant.split()
    cfg = recipe_config(f"variant={name}", *TINY, "collector.total_frames=144", *extra)
    full = []
    train(cfg, tmp_path / "full", log_metrics=lambda m, s: full.append((s, dict(m))))

    # Ctrl-C after the 5th batch: the run stops at the batch's end with a checkpoint
    cut = []

    def interrupt(frames, metrics):
        if frames == 5 * cfg.collector.frames_per_batch:
            os.kill(os.getpid(), signal.SIGINT)

    trainer = Trainer(cfg, tmp_path / "cut", log_metrics=lambda m, s: cut.append((s, dict(m))),
                      on_batch=interrupt)
    with pytest.raises(TrainingStopped):
        trainer.run()
    trainer.close()
    assert (tmp_path / "cut" / CHECKPOINT).exists()
    assert cut[-1][0] == 5 * cfg.collector.frames_per_batch

    resumed = Trainer.resume(tmp_path / "cut", log_metrics=lambda m, s: cut.append((s, dict(m))))
    assert resumed.frames == 5 * cfg.collector.frames_per_batch
    try:
        resumed.run()
    finally:
        resumed.close()
    assert _metrics_without_time(cut) == _metrics_without_time(full)


def test_a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint(tmp_path):
    cfg = replace_settings(_tiny_has(), {"checkpoint.interval": 2})
    digest = {}

    def poison(frames, metrics):
        path = tmp_path / CHECKPOINT
        if frames == 5 * cfg.collector.frames_per_batch:  # after the checkpoint of iteration 4
            digest["kept"] = hashlib.sha256(path.read_bytes()).hexdigest()
            with torch.no_grad():
                next(trainer.agent.low_loss.qvalue_network_params.values(True, True)).fill_(float("nan"))

    trainer = Trainer(cfg, tmp_path, on_batch=poison)
    with pytest.raises(TrainingDiverged, match=r"learner 'low' at env step \d+") as info:
        trainer.run()
    trainer.close()
    assert hashlib.sha256((tmp_path / CHECKPOINT).read_bytes()).hexdigest() == digest["kept"]
    assert info.value.checkpoint == tmp_path / CHECKPOINT and info.value.learner == "low"
    assert f"the last good state is in {tmp_path / CHECKPOINT}" in str(info.value)


def test_a_non_finite_loss_before_any_checkpoint_says_so(tmp_path):
    cfg = replace_settings(_tiny_has(), {"checkpoint.interval": 0})

    def poison(frames, metrics):
        with torch.no_grad():
            next(trainer.agent.low_loss.qvalue_network_params.values(True, True)).fill_(float("nan"))

    trainer = Trainer(cfg, tmp_path, on_batch=poison)
    with pytest.raises(TrainingDiverged, match="no checkpoint had been written yet") as info:
        trainer.run()
    trainer.close()
    assert info.value.checkpoint is None and not (tmp_path / CHECKPOINT).exists()


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["env.task=FetchJump"], "env.task must be one of"),
        (["scheduler.k=0"], "scheduler.k must be an integer >= 1, got 0"),
        (["scheduler.option_dim=0"], "scheduler.option_dim must be"),
        (["collector.total_frames=500", "collector.warmup_frames=1000"],
         r"collector.warmup_frames must be < collector.total_frames \(500\)"),
        (["env.num_envs=3"], "env.num_envs must be a divisor of"),
        (["replay_buffer.batch_size=512", "replay_buffer.size=256"],
         r"replay_buffer.batch_size must be <= replay_buffer.size \(256\)"),
        (["scheduler.eta=2"], r"scheduler.eta must be in \[0, 1\], got 2"),
        (["scheduler.ell=-0.1"], "scheduler.ell must be in"),
        (["scheduler.termination=adaptive", "scheduler.discrete=true"], "scheduler.discrete=True"),
        (["scheduler.beta_scale=gap"], "scheduler.beta_scale must be one of"),
        (["eval.switch=max"], "eval.switch must be one of"),
        (["low_level.input=goal"], "low_level.input must be one of"),
        # types, from the dataclasses' annotations
        (["optim.lr=abc"], "optim.lr must be a number \\(float\\), got 'abc'"),
        (["scheduler.k=abc"], "scheduler.k must be an integer, got 'abc'"),
        (["seed=abc"], "seed must be an integer, got 'abc'"),
        (["seed=-1"], "seed must be in"),
        (["network.hidden=256"], "network.hidden must be a list of integers, got 256"),
        (["scheduler.incentive_sign=3"], "scheduler.incentive_sign must be one of"),
        (["discriminator.input=pixels"], "discriminator.input must be one of"),
        (["logger.backends=csv"], "logger.backends must be a list of strings"),
        (["env.max_episode_steps=0"], "env.max_episode_steps must be"),
        (["scheduler.cut_segments=truncate"], "scheduler.cut_segments must be one of"),
    ],
)
def test_a_bad_config_fails_before_any_work(overrides, message):
    with pytest.raises(ValueError, match=message):
        recipe_config(*overrides)


def test_resume_refuses_a_missing_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Trainer.resume(tmp_path)


def test_train_config_defaults_are_valid():
    TrainConfig().validate()
    HASConfig().validate()
    # the recipe's algorithm=NAME is hydra's group choice; the library names a bad one
    with pytest.raises(ValueError, match=r"^algorithm must be one of \('has', 'sac'"):
        replace_settings(TrainConfig(), {"algorithm": "dqn"}).validate()


def test_a_run_stores_and_checkpoints_its_tasks_action_scale(tmp_path):
    cfg = recipe_config(*TINY, "collector.total_frames=36", "checkpoint.interval=1")
    assert cfg.low_level.action_scale is None  # the recipe leaves it to the task
    trainer = Trainer(cfg, tmp_path)
    try:
        assert trainer.cfg.low_level.action_scale == 1.0  # PointMass: the whole box
        trainer.run()
    finally:
        trainer.close()
    resumed = Trainer.resume(tmp_path)
    try:
        assert resumed.cfg.low_level.action_scale == 1.0
    finally:
        resumed.close()


FETCH_TINY = [*TINY, "env.task=FetchReach", "env.num_envs=1", "collector.frames_per_batch=25",
              "collector.total_frames=150", "collector.warmup_frames=50"]


def _stopped_by_ctrl_c(cfg: TrainConfig, run_dir, at_frames: int) -> Trainer:
    """A run stopped by SIGINT after ``at_frames`` env steps (its checkpoint written)."""
    trainer = _stopped_by_ctrl_c_open(cfg, run_dir, at_frames)
    trainer.close()
    return trainer


def _stopped_by_ctrl_c_open(cfg: TrainConfig, run_dir, at_frames: int) -> Trainer:
    """A run stopped by SIGINT after ``at_frames`` env steps (its checkpoint written), left
    open: its envs can still be stepped."""

    def interrupt(frames, metrics):
        if frames == at_frames:
            os.kill(os.getpid(), signal.SIGINT)

    trainer = Trainer(cfg, run_dir, on_batch=interrupt)
    with pytest.raises(TrainingStopped):
        trainer.run()
    return trainer


def test_the_time_limit_reaches_the_training_and_evaluation_envs():
    cfg = recipe_config(*FETCH_TINY, "env.max_episode_steps=51", "collector.frames_per_batch=51",
                        "collector.total_frames=102", "collector.warmup_frames=101")
    trainer = Trainer(cfg, None)
    try:
        trainer.run()
        assert trainer.max_eval_steps == 51
        for env in (trainer.env, trainer.eval_env):
            truncated = env.rollout(52, trainer.agent.policy, break_when_any_done=False)["next", "truncated"]
            # (time, 1) for the training env, (envs, time, 1) for the evaluation batch
            steps = truncated.reshape(-1, 52).nonzero()[:, 1]
            assert steps.tolist() == [50] * truncated.reshape(-1, 52).shape[0]
        # two whole episodes of 17 three-step segments each
        assert len(trainer.buffers["high"]) == 34
    finally:
        trainer.close()


def test_a_fetch_run_resumes_with_fresh_episodes(tmp_path):
    _stopped_by_ctrl_c(recipe_config(*FETCH_TINY), tmp_path, at_frames=75)
    resumed = Trainer.resume(tmp_path)
    try:
        result = resumed.run()
        n_low = len(resumed.buffers["low"])
    finally:
        resumed.close()
    assert result["final"]["frames"] == 150
    # MuJoCo's state is not in the checkpoint: the resumed run starts new episodes, so the
    # step kept at the stop (waiting for its successor) is dropped rather than joined to a
    # state of another episode: 74 low-level transitions before the stop, 74 after.
    assert n_low == 2 * (75 - 1)


def test_a_resumed_fetch_run_continues_its_goal_sequence(tmp_path):
    from torchrl_has import _keys

    cfg = recipe_config(*FETCH_TINY, "collector.total_frames=250")
    stopped = _stopped_by_ctrl_c_open(cfg, tmp_path, at_frames=125)  # after the evaluation at 100
    resumed, fresh = Trainer.resume(tmp_path), Trainer(cfg)
    try:
        # the next resets of the resumed run meet the goals the uninterrupted run would have
        # met (the eval env: 2 envs in a SerialEnv; the training env: one GymEnv) ...
        for env in ("eval_env", "env"):
            want = getattr(stopped, env).reset()[_keys.DESIRED_GOAL]
            torch.testing.assert_close(getattr(resumed, env).reset()[_keys.DESIRED_GOAL], want, rtol=0, atol=0)
            # ... not the start of the sequence again, as a run built from the seed does
            assert not torch.equal(getattr(fresh, env).reset()[_keys.DESIRED_GOAL], want)
    finally:
        for t in (stopped, resumed, fresh):
            t.close()


def test_a_fetch_her_run_drops_the_held_rows_of_the_restarted_episodes(tmp_path):
    trainer = _stopped_by_ctrl_c(recipe_config(*FETCH_TINY, "variant=sac_her"), tmp_path, at_frames=75)
    assert trainer.buffers["sac"].pending == 25  # the second episode, held until its end
    resumed = Trainer.resume(tmp_path)
    assert resumed.buffers["sac"].pending == 0  # that episode restarted: its rows go
    try:
        resumed.run()
        rb = resumed.buffers["sac"]
    finally:
        resumed.close()
    # the first episode (steps 0-49) and the first after the resume (75-124) are stored
    # whole; 125-149 wait for their episode's end
    assert (len(rb), rb.pending) == (100, 25)


def test_a_fetch_her_run_that_drops_cut_segments_trains_its_high_level_on_whole_episodes(tmp_path):
    # 50-step episodes at k = 3 end in a 2-step segment: marked, it ends its episode in the
    # relabelling buffer and is not stored
    cfg = recipe_config(*FETCH_TINY, "variant=has_her", "scheduler.cut_segments=drop")
    trainer = Trainer(cfg, tmp_path)
    try:
        trainer.run()
        rb = trainer.buffers["high"]
        stored = rb.storage[: len(rb)]
    finally:
        trainer.close()
    assert rb.drop_cut and trainer.n_updates["high"] > 0
    # three episodes of 50 steps: 16 whole segments each, none held back
    assert (len(rb), rb.pending) == (48, 0)
    assert (stored["segment_length"] == 3).all()
    assert int(stored["next", "episode_end"].sum()) == 3 and not stored["next", "done"].any()


def test_a_checkpoint_config_rebuilds_the_config_it_was():
    from torchrl_has.train import config_from_dict

    cfg = replace_settings(TrainConfig(), {"scheduler.beta_scale": "none", "network.hidden": (16, 8)})
    assert config_from_dict(dataclasses.asdict(cfg)) == cfg
    hrac = TrainConfig(algorithm="hiro", hiro=HIROConfig(adjacency=True))
    assert config_from_dict(dataclasses.asdict(hrac)) == hrac and hrac.scheduler is None


def test_an_extended_resume_keeps_the_incentive_horizon_it_started_with(tmp_path):
    cfg = recipe_config("variant=has", *TINY)
    _stopped_by_ctrl_c(cfg, tmp_path, at_frames=5 * cfg.collector.frames_per_batch)
    budget = cfg.collector.total_frames
    resumed = Trainer.resume(tmp_path, total_frames=2 * budget)
    try:
        assert resumed.cfg.collector.total_frames == 2 * budget
        # T of Eq. 8 does not jump
        assert resumed.horizon == budget and int(resumed.agent.termination.total_steps) == budget
        resumed.run()
    finally:
        resumed.close()
    again = Trainer.resume(tmp_path)  # the extended run's checkpoint keeps both
    again.close()
    assert (again.cfg.collector.total_frames, again.horizon) == (2 * budget, budget)
    with pytest.raises(ValueError, match="collector.total_frames must be >= .* already trained"):
        Trainer.resume(tmp_path, total_frames=budget)


def test_object_move_rate_by_hand():
    from tensordict import TensorDict

    from torchrl_has import _keys
    from torchrl_has.train import batch_metrics

    ag = torch.zeros(4, 3)
    step = torch.tensor([[0.002, 0, 0], [0.0005, 0, 0], [0, 0, 0], [0, -0.0008, -0.0008]])  # 2 mm, 0.5 mm, 0, 1.13 mm
    batch = TensorDict({_keys.ACHIEVED_GOAL: ag,
                        "next": {_keys.ACHIEVED_GOAL: ag + step, _keys.IS_SUCCESS: torch.zeros(4, 1),
                                 _keys.DONE: torch.zeros(4, 1, dtype=torch.bool)}}, [4])
    assert batch_metrics(batch, object_task=True)["train/object_move_rate"] == pytest.approx(0.5)
    assert "train/object_move_rate" not in batch_metrics(batch)


def test_has_object_names_the_tasks_with_an_object():
    from torchrl_has.envs import has_object
    from torchrl_has.settings import ConfigError

    assert [has_object(t) for t in ("FetchPush", "FetchPickAndPlace-v4", "FetchSlide", "FetchReach", "PointMass")] == \
        [True, True, True, False, False]
    with pytest.raises(ConfigError):
        has_object("FetchJump")


def test_a_push_run_logs_how_often_the_object_moves(tmp_path):
    logged: dict[str, float] = {}
    cfg = recipe_config(*FETCH_TINY, "env.task=FetchPush", "collector.total_frames=75")
    trainer = Trainer(cfg, log_metrics=lambda m, step: logged.update(m))
    try:
        trainer.run()
    finally:
        trainer.close()
    assert 0.0 <= logged["train/object_move_rate"] <= 1.0
    reach: dict[str, float] = {}
    trainer = Trainer(recipe_config(*FETCH_TINY, "collector.total_frames=75"), log_metrics=lambda m, step: reach.update(m))
    try:
        trainer.run()
    finally:
        trainer.close()
    assert "train/goal_visit_rate" in reach and "train/object_move_rate" not in reach


@pytest.mark.parametrize("task,variant,limit", [("PointMassFar", "has", None), ("PointMaze_UMaze", "has", None),
                                                ("PointMaze_UMaze", "sac_her", 10), ("AntMaze_UMaze", "has", 20)])
def test_the_suite_tasks_train_and_evaluate_whole_episodes(task, variant, limit):
    # the relabelling buffer samples ended episodes only: sac_her gets 10-step ones
    cfg = recipe_config(f"variant={variant}", *TINY, f"env.task={task}", "collector.total_frames=48",
                        f"env.max_episode_steps={limit or 'null'}")
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
        assert trainer.max_eval_steps == limit or {"PointMassFar": 100, "PointMaze_UMaze": 300, "AntMaze_UMaze": 700}[task]
    finally:
        trainer.close()
    assert all(n > 0 for n in result["final"]["updates"].values())
    last = result["evals"][-1]
    # an evaluation episode either reached the goal or ran the task's whole time limit
    assert 1 <= last["eval/episode_length"] <= trainer.max_eval_steps
    # each evaluation records its wall clock, and the run their sum
    assert last["time/eval"] > 0 and result["final"]["eval_wall_clock_s"] >= last["time/eval"]
    assert 0 < last["time/wall_clock_s"] <= result["final"]["wall_clock_s"]


def test_the_skills_width_is_a_recipe_setting():
    cfg = recipe_config("low_level.hidden=[64,64]", "discriminator.hidden=[32]")
    assert cfg.low_level.hidden == (64, 64) and cfg.discriminator.hidden == (32,) and cfg.network.hidden == (256, 256)
    assert recipe_config().low_level.hidden is None
