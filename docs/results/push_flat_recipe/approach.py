"""Does a trained FetchPush policy approach the object? Deterministic episodes from a run's
checkpoint (or the zero action, or uniform random actions, on the same episodes): the
gripper-object distance at the start and its minimum, the share of episodes that bring the
gripper within 5 cm of the object and that move the object over 1 cm, and the gripper
commands' mean size and share saturated (|a| > 0.95).

    MUJOCO_GL=egl python approach.py RUN_DIR EPISODES SEED [policy|zero|random]
"""
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl_has import _keys
from torchrl_has.train import load_trained, make_train_env

src, episodes, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
mode = sys.argv[4] if len(sys.argv) > 4 else "policy"
cfg, agent = load_trained(src)
env = make_train_env(cfg, seed=seed, num_envs=1)
torch.manual_seed(seed)


def _zero(td):
    return td.set(_keys.ACTION, torch.zeros(env.action_spec.shape))


out = []
for ep in range(episodes):
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        if mode == "policy":
            td = env.rollout(50, agent.policy, break_when_any_done=False)
        else:
            td = env.rollout(50, _zero if mode == "zero" else None, break_when_any_done=False)
    s = td[_keys.STATE].reshape(-1, td[_keys.STATE].shape[-1])
    grip, obj = s[:, :3], s[:, 3:6]
    d = (grip - obj).norm(dim=-1)
    a = td[_keys.ACTION].reshape(-1, td[_keys.ACTION].shape[-1])
    out.append(dict(d0=d[0].item(), dmin=d.min().item(), obj_moved=(obj[-1] - obj[0]).norm().item(),
                    a_abs=a[:, :3].abs().mean().item(), sat=(a[:, :3].abs() > 0.95).float().mean().item(),
                    success=float(td["next", "is_success"].reshape(-1)[-1]) if ("next", "is_success") in td.keys(True) else None))
env.close()
def m(k): return sum(o[k] for o in out) / len(out)
print(json.dumps({"source": src, "mode": mode, "episodes": episodes,
                  "start_dist": m("d0"), "min_dist": m("dmin"), "within_5cm": sum(o["dmin"] < 0.05 for o in out) / len(out),
                  "object_moved_gt_1cm": sum(o["obj_moved"] > 0.01 for o in out) / len(out),
                  "mean_abs_action_xyz": m("a_abs"), "saturated_share": m("sat")}, indent=1))
