#!/bin/bash
# session 11, lane A (2): flat sac with env.reward=contact on FetchPush 200k seed 0 (code20 = 58e423b; resumable)
cd /work/code20
export PYTHONPATH=/work/code20 OMP_NUM_THREADS=1 MUJOCO_GL=egl WANDB_MODE=offline
/work/main/.venv/bin/python recipes/sweep.py --engine process --variants sac --seeds 0 --jobs 1 --out /work/runs/push_contact env.task=FetchPush collector.total_frames=200000 env.reward=contact
