"""Hindsight goal relabelling (HER) for the flat baselines and both HAS levels.

:class:`GoalRelabelBuffer` is TorchRL's ``HERReplayBuffer`` (its episode bookkeeping and
its goal sampling strategies, "future" by default) with three things this library's data
needs on top, each small:

1. **Whole episodes, contiguous.** ``HERReplayBuffer`` finds an episode as the rows
   between two done flags of a 1-D storage, so an episode's rows must be stored together.
   A batched collector interleaves envs, and an episode spans batches; ``extend`` therefore
   holds each trajectory's rows (by the collector's ``("collector", "traj_ids")``) until
   its episode ends, and then writes it in one piece.
2. **The goal inside the observation.** The agent sees ``cat(state, desired_goal)``
   (:func:`~torchrl_has.envs.make_env`); a relabelled goal is written there too, at the
   root and in ``"next"``, so the actor, the critic and its bootstrap all read it.
3. **Exact rewards, also over segments.** The reward is recomputed with the env's own
   :class:`~torchrl_has.envs.GoalReward`. A HAS high-level transition covers a segment
   of up to k env steps, and its reward R_t is their sum (Eq. 2): it is recomputed over
   the segment's stored achieved goals (``"segment_achieved_goal"``, see
   :class:`~torchrl_has.data.TransitionBuilder`), not approximated from the end state.
   Where reaching the goal ends the episode (the toy), the relabelled transition
   terminates at the first step that reaches the new goal, and R_t counts the steps up to
   it.
4. **Dropped cut segments** (``drop_cut=True``, HAS's ``cut_segments="drop"``): the
   segment that the time limit cuts short is the only high-level transition with the
   episode's done flag. It arrives marked (``TransitionBuilder(cut_segments="mark")``),
   ends its episode here, and is not stored; the transition before it is stored as the
   episode's last (``("next", "episode_end")``, the episode bound read at sampling), and
   keeps its bootstrap.

Goals are achieved goals of *later* steps: with ``achieved_goal_key=("next",
"achieved_goal")`` TorchRL's "future" strategy draws, for the row of step t, one of
ag_{t+1} .. ag_T of the same episode, as the HER paper does. Option and segment
bookkeeping (options, switch, beta, segment length, ...) is never touched.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import HERReplayBuffer, TensorDictReplayBuffer

from torchrl_has import _keys
from torchrl_has.envs import GoalReward

# drop_cut: the episode bound of the stored rows (the done flag went with the cut row)
EPISODE_END = "episode_end"


def her_ratio(ratio: float | None = None) -> float:
    """The share of each sampled batch to relabel (``None``: 0.8, the HER paper's k = 4
    relabelled samples per original one, a share k / (k + 1))."""
    ratio = 0.8 if ratio is None else float(ratio)
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(f"her ratio must be in [0, 1], got {ratio}")
    return ratio


class GoalRelabelBuffer(HERReplayBuffer):
    """A replay buffer that relabels desired goals in hindsight, at sample time.

    Args:
        goal_reward: the env's reward as a function of goals (:class:`GoalReward`).

    Keyword Args:
        her_ratio: share of each sampled batch that is relabelled (see :func:`her_ratio`).
        strategy: TorchRL's ``"future"`` (default), ``"final"``, ``"episode"`` or ``"random"``.
        segment: ``False``: one env step per transition (flat SAC, the HAS low level);
            ``True``: HAS high-level transitions, whose reward is recomputed over
            ``"segment_achieved_goal"[:segment_length]``.
        observation_keys: observations that end with the desired goal (rewritten with it).
        traj_key: the trajectory id that groups rows into episodes on ``extend``; rows
            without it are written as they come (they must then arrive episode by episode).
        drop_cut: high-level rows carry ``("next", "segment_cut")``
            (``TransitionBuilder(cut_segments="mark")``): a cut row ends its episode and is
            not stored (item 4 above).
        **kwargs: ``storage``, ``batch_size``, ... of ``TensorDictReplayBuffer``.

    ``sample(return_info=True)`` also returns ``info["relabelled"]``, a bool mask of the
    rows that got a new goal.

    Example:
        >>> from torchrl.data import LazyTensorStorage
        >>> rb = GoalRelabelBuffer(GoalReward("PointMass"), storage=LazyTensorStorage(1000),
        ...                        batch_size=64)
        >>> # for batch in collector: rb.extend(batch.reshape(-1)); td = rb.sample()
    """

    def __init__(
        self,
        goal_reward: GoalReward,
        *,
        her_ratio: float = 0.8,
        strategy: str = "future",
        segment: bool = False,
        observation_keys: tuple[str, ...] = (_keys.OBSERVATION,),
        traj_key=_keys.TRAJ_IDS,
        drop_cut: bool = False,
        **kwargs,
    ) -> None:
        self.drop_cut = bool(drop_cut)
        if self.drop_cut:
            kwargs.setdefault("end_key", ("next", EPISODE_END))
        super().__init__(
            reward_fn=self._reward,
            her_ratio=her_ratio,
            strategy=strategy,
            goal_key=_keys.DESIRED_GOAL,
            achieved_goal_key=("next", _keys.ACHIEVED_GOAL),
            **kwargs,
        )
        self.goal_reward = goal_reward
        self.segment = bool(segment)
        self.observation_keys = tuple(observation_keys)
        self.traj_key = traj_key
        self._pending: TensorDictBase | None = None
        self._writes = 0  # see _storage_cache_key

    # --- writing whole episodes -------------------------------------------------------------
    def extend(self, data: TensorDictBase, **kwargs):
        """Stores the rows of every episode that has ended; keeps the others until it does."""
        if data.ndim != 1:
            data = data.reshape(-1)
        has_cut = ("next", _keys.SEGMENT_CUT) in data.keys(True)
        if has_cut != self.drop_cut:
            raise ValueError(
                "rows with ('next', 'segment_cut') need GoalRelabelBuffer(drop_cut=True)"
                if has_cut else
                "drop_cut=True needs rows with ('next', 'segment_cut'): build the high-level "
                "transitions with TransitionBuilder(cut_segments='mark')"
            )
        if self.traj_key not in data.keys(True):
            self._writes += 1
            return super().extend(self._without_cut(data), **kwargs)
        if self.pending:
            data = torch.cat([self._pending, data.select(*self._pending.keys(True, True))])
        traj = data.get(self.traj_key).reshape(-1)
        done = data.get(("next", _keys.DONE)).reshape(-1)
        finished = torch.isin(traj, traj[done])
        self._pending = data[~finished].clone()
        if not finished.any():
            return None
        rows = data[finished]
        # stable: keeps each episode's rows in time order
        order = torch.sort(rows.get(self.traj_key).reshape(-1), stable=True).indices
        self._writes += 1
        return super().extend(self._without_cut(rows[order]), **kwargs)

    def _without_cut(self, rows: TensorDictBase) -> TensorDictBase:
        """``drop_cut``: rows (whole episodes in time order) without the cut ones, the row
        before each cut one marked as its episode's last."""
        if not self.drop_cut:
            return rows
        done = rows.get(("next", _keys.DONE)).reshape(-1)
        cut = rows.get(("next", _keys.SEGMENT_CUT)).reshape(-1)
        end = done & ~cut
        before = cut.nonzero().reshape(-1) - 1
        before = before[before >= 0]
        if self.traj_key in rows.keys(True):
            traj = rows.get(self.traj_key).reshape(-1)
            before = before[traj[before] == traj[before + 1]]
        # a done row before the cut one is another episode's end: it stays one
        end[before] = True
        rows = rows[~cut].exclude(("next", _keys.SEGMENT_CUT))
        rows.set(("next", EPISODE_END), end[~cut].reshape(rows.get(("next", _keys.DONE)).shape))
        return rows

    def _storage_cache_key(self, storage) -> tuple:
        # HERReplayBuffer (TorchRL 0.15) keys its episode cache on the storage's last
        # cursor, which is a tensor once the storage has wrapped: comparing two of them
        # raised "Boolean value of Tensor ... is ambiguous" at the first sample after a
        # write to a full buffer. A count of this buffer's writes changes exactly when the
        # stored rows do.
        return (len(storage), self._writes)

    @property
    def pending(self) -> int:
        """Rows held back until their episode ends."""
        # TensorDict.numel() is 1 for an empty batch, hence the batch size's
        return 0 if self._pending is None else self._pending.batch_size.numel()

    def discard_unfinished(self) -> int:
        """Drops the held rows (their episodes will not go on, e.g. after a resume that
        restarted the envs); returns how many were dropped."""
        dropped = self.pending
        self._pending = None
        return dropped

    # --- relabelling ------------------------------------------------------------------------
    def _sample(self, batch_size: int):
        self._validate_storage_keys()
        data, info = TensorDictReplayBuffer._sample(self, batch_size)
        n = data.shape[0]
        relabelled = torch.zeros(n, dtype=torch.bool)
        n_her = int(n * self.her_ratio)
        episode_ends = self._get_episode_ends(self._storage)
        if n_her and len(episode_ends):
            idx = info["index"]
            idx = torch.as_tensor(idx[0] if isinstance(idx, tuple) else idx)[:n_her]
            starts, ends = self._get_episode_range(idx, episode_ends)
            source = self._sample_goal_indices(idx, starts, ends, len(self._storage))
            goals = self._storage.get(source).get(self.achieved_goal_key)
            data = torch.cat([self.relabel(data[:n_her], goals), data[n_her:]])
            relabelled[:n_her] = True
        info["relabelled"] = relabelled
        return data, info

    def relabel(self, td: TensorDictBase, goal: torch.Tensor) -> TensorDictBase:
        """``td`` with ``goal`` as its desired goal: goals, observations, reward, termination."""
        td = td.clone()
        goal = goal.to(td.get(_keys.DESIRED_GOAL).dtype)
        gdim = goal.shape[-1]
        for prefix in ((), ("next",)):
            td.set(prefix + (_keys.DESIRED_GOAL,), goal)
            for key in self.observation_keys:
                obs = td.get(prefix + (key,))
                if obs is None:
                    continue
                obs = obs.clone()
                obs[..., -gdim:] = goal
                td.set(prefix + (key,), obs)
        reward, success = self._reward_and_success(td)
        td.set(self.reward_key, reward)
        if self.goal_reward.terminates_on_success:
            terminated = success.reshape(td.get(("next", _keys.TERMINATED)).shape)
            td.set(("next", _keys.TERMINATED), terminated)
            truncated = td.get(("next", _keys.TRUNCATED), None)
            done = terminated if truncated is None else terminated | truncated
            td.set(("next", _keys.DONE), done)
            if ("next", _keys.OPTION_END) in td.keys(True):
                td.set(("next", _keys.OPTION_END), td.get(("next", _keys.OPTION_END)) | terminated)
        return td

    def _reward(self, td: TensorDictBase) -> torch.Tensor:
        return self._reward_and_success(td)[0]

    def _reward_and_success(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        goal = td.get(_keys.DESIRED_GOAL)
        if not self.segment:
            reward = self.goal_reward(td.get(("next", _keys.ACHIEVED_GOAL)), goal)
            return reward, reward == 0
        achieved = td.get(_keys.SEGMENT_ACHIEVED_GOAL)  # [n, k, goal_dim]
        length = td.get(_keys.SEGMENT_LENGTH).reshape(-1, 1)
        step_reward = self.goal_reward(achieved, goal.unsqueeze(-2)).squeeze(-1)  # [n, k]
        in_segment = torch.arange(achieved.shape[-2]) < length
        reached = (step_reward == 0) & in_segment
        if self.goal_reward.terminates_on_success:
            # the episode ends at the first step that reaches the goal: count up to it
            before = torch.cumsum(reached.int(), -1) - reached.int()
            in_segment = in_segment & (before == 0)
        reward = (step_reward * in_segment).sum(-1, keepdim=True)
        return reward, reached.any(-1, keepdim=True)

    def _validate_storage_keys(self) -> None:
        if self._keys_validated or len(self._storage) == 0:
            return
        super()._validate_storage_keys()
        row = self._storage.get(torch.tensor([0]))
        if self.segment and _keys.SEGMENT_ACHIEVED_GOAL not in row.keys():
            raise KeyError(
                f"high-level transitions carry no {_keys.SEGMENT_ACHIEVED_GOAL!r}: build them "
                "with TransitionBuilder(k, segment_goals=True)"
            )
        goal = row.get(_keys.DESIRED_GOAL)
        for key in self.observation_keys:
            obs = row.get(key, None)
            if obs is not None and not torch.equal(obs[..., -goal.shape[-1]:], goal):
                raise ValueError(
                    f"{key!r} does not end with {_keys.DESIRED_GOAL!r}: relabelling writes the "
                    "new goal into its last goal_dim entries (make_env builds it as "
                    "cat(state, desired_goal)); pass observation_keys=() if the goal is elsewhere"
                )

    # --- checkpoints ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        state = super().state_dict()
        state["_pending"] = self._pending
        return state

    def load_state_dict(self, state_dict: dict) -> None:
        state_dict = dict(state_dict)
        self._pending = state_dict.pop("_pending", None)
        super().load_state_dict(state_dict)
        self._writes += 1  # other rows: rebuild the episode cache

    def empty(self, empty_write_count: bool = True) -> None:
        super().empty(empty_write_count=empty_write_count)
        self._pending = None
        self._writes += 1
