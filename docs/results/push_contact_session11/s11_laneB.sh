#!/bin/bash
# session 11, lane B: resume has_her s1 on FetchPush 200k (code19), then FetchReach 30k seeds 3-4 at defaults and at action_scale=0.35 (code18, the family sweep's code)
cd /work/code19
export PYTHONPATH=/work/code19 OMP_NUM_THREADS=1 MUJOCO_GL=egl WANDB_MODE=offline
/work/main/.venv/bin/python recipes/sweep.py --engine process --jobs 1 --out /work/runs/push200k env.task=FetchPush collector.total_frames=200000 --variants has_her --seeds 1
cd /work/code18
export PYTHONPATH=/work/code18
C="env.task=FetchReach collector.total_frames=30000"
PY=/work/main/.venv/bin/python
$PY recipes/sweep.py --engine process --variants has --seeds 3 --jobs 1 --out /work/runs/i12/as035 $C low_level.action_scale=0.35
$PY recipes/sweep.py --engine process --variants has --seeds 3 --jobs 1 --out /work/runs/i12/def_s34 $C
$PY recipes/sweep.py --engine process --variants has --seeds 4 --jobs 1 --out /work/runs/i12/as035 $C low_level.action_scale=0.35
$PY recipes/sweep.py --engine process --variants has --seeds 4 --jobs 1 --out /work/runs/i12/def_s34 $C
