"""The per-window behaviour figures shared by `behaviour.py` (this library's runs) and
`sb3_behaviour.py` (the outside reference's): plain numpy on the collected rows, so both
environments compute them the same way.

Columns, per window of collected env steps (Fetch observation layout: gripper position 0-2,
object position 3-5, object relative to gripper 6-8):
- object_moving_pct: steps in which the object moved over 1 mm (this library's
  `train/object_move_rate`, torchrl_has.transforms.contact.OBJECT_MOVE_THRESHOLD);
- gripper_object_m: mean gripper-object distance; near_5cm_pct: steps within 5 cm of it;
- gripper_z_m: mean gripper height (the table top is near 0.42 m);
- saturated_pct: action components with |a| > 0.99 (the box is [-1, 1]).
"""

from __future__ import annotations

import numpy as np

MOVE_THRESHOLD = 1e-3


def windows(obs: np.ndarray, achieved: np.ndarray, next_achieved: np.ndarray, action: np.ndarray,
            width: int = 10_000) -> dict[str, dict[str, float]]:
    moved = np.linalg.norm(next_achieved - achieved, axis=-1) > MOVE_THRESHOLD
    distance = np.linalg.norm(obs[:, 6:9], axis=-1)
    out = {}
    for lo in range(0, len(obs), width):
        s = slice(lo, lo + width)
        out[f"{lo // 1000}-{(lo + width) // 1000}k"] = {
            "object_moving_pct": round(100 * float(moved[s].mean()), 2),
            "gripper_object_m": round(float(distance[s].mean()), 3),
            "near_5cm_pct": round(100 * float((distance[s] < 0.05).mean()), 2),
            "gripper_z_m": round(float(obs[s, 2].mean()), 3),
            "saturated_pct": round(100 * float((np.abs(action[s]) > 0.99).mean()), 1),
        }
    return out


def table(figures: dict[str, dict[str, float]], every: int = 2) -> str:
    cols = ["object_moving_pct", "gripper_object_m", "near_5cm_pct", "gripper_z_m", "saturated_pct"]
    lines = ["window " + " ".join(f"{c:>18s}" for c in cols)]
    for i, (name, row) in enumerate(figures.items()):
        if i % every == 0:
            lines.append(f"{name:>8s} " + " ".join(f"{row[c]:18.3f}" for c in cols))
    return "\n".join(lines)
