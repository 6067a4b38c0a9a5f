"""SACR's action repeat: TorchRL's FrameSkipTransform, which repeats an action across its
episode's end, and the env steps the trainer counts for it."""

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, FrameSkipTransform, TransformedEnv
from torchrl_has.settings import replace_settings


class Counter(EnvBase):
    """A batch of envs whose observation counts env steps; env i ends after limits[i] steps
    (truncated), reward 1 per step."""

    def __init__(self, limits):
        super().__init__(batch_size=[len(limits)])
        self.limits = torch.tensor(limits).unsqueeze(-1)
        shape = (len(limits), 1)
        self.observation_spec = Composite(count=Unbounded(shape, dtype=torch.long), shape=self.batch_size)
        self.action_spec = Bounded(-1.0, 1.0, shape)
        self.reward_spec = Unbounded(shape)
        self.full_done_spec = Composite(
            done=Unbounded(shape, dtype=torch.bool), terminated=Unbounded(shape, dtype=torch.bool),
            truncated=Unbounded(shape, dtype=torch.bool), shape=self.batch_size)
        self.count = torch.zeros(shape, dtype=torch.long)

    def _reset(self, tensordict):
        self.count = torch.zeros_like(self.count)
        false = torch.zeros_like(self.count, dtype=torch.bool)
        return TensorDict(count=self.count.clone(), done=false, terminated=false.clone(),
                          truncated=false.clone(), batch_size=self.batch_size)

    def _step(self, tensordict):
        self.count = self.count + 1
        truncated = self.count >= self.limits
        return TensorDict(count=self.count.clone(), reward=torch.ones(self.count.shape),
                          done=truncated.clone(), terminated=torch.zeros_like(truncated),
                          truncated=truncated, batch_size=self.batch_size)

    def _set_seed(self, seed):
        return seed


def _steps(env, n):
    td = env.reset()
    out = []
    for _ in range(n):
        td = env.step(td.set("action", torch.zeros(env.action_spec.shape)))
        out.append(td.get("next").clone())
        td = td.get("next")
    return out


def test_torchrl_s_frame_skip_runs_past_the_end():
    """Each env steps its 3 repeats whatever its done flag says (SACR's reading)."""
    _, second = _steps(TransformedEnv(Counter([4, 6]), FrameSkipTransform(3)), 2)
    assert second["count"].flatten().tolist() == [6, 6]
    assert second["reward"].flatten().tolist() == [3.0, 3.0]


def test_sacr_on_fetch_runs_one_step_past_the_time_limit():
    from torchrl_has.train import TrainConfig, make_train_env

    cfg = replace_settings(TrainConfig(), {"env.task": "FetchReach", "algorithm": "sac", "action_repeat": 3})
    env = make_train_env(cfg, seed=0, num_envs=1)
    td = env.rollout(17, break_when_any_done=False)
    assert td["next", "truncated"].flatten().nonzero().flatten().tolist() == [16]
    assert env.base_env._env._elapsed_steps == 51
    env.close()


def test_the_trainer_counts_action_repeat_env_steps_per_agent_step():
    from types import SimpleNamespace

    from torchrl_has.train import Trainer, TrainConfig, make_train_env

    # PointMass episodes of 5 env steps: agent steps of 3, the repeat running past the end
    cfg = replace_settings(TrainConfig(), {"env.task": "PointMass", "algorithm": "sac", "action_repeat": 3, "env.max_episode_steps": 5})
    env = make_train_env(cfg, seed=0, num_envs=1)
    td = env.rollout(4, break_when_any_done=False)
    assert td["next", "done"].flatten().tolist() == [False, True, False, True]
    assert Trainer._env_steps(SimpleNamespace(cfg=cfg), td) == 12
    env.close()
