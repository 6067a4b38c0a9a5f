#!/bin/bash
# session 11, lane A: FetchPush 200k seed 1: resume has, then sac_her (code19)
cd /work/code19
export PYTHONPATH=/work/code19 OMP_NUM_THREADS=1 MUJOCO_GL=egl WANDB_MODE=offline
S="/work/main/.venv/bin/python recipes/sweep.py --engine process --jobs 1 --out /work/runs/push200k env.task=FetchPush collector.total_frames=200000"
$S --variants has --seeds 1
$S --variants sac_her --seeds 1
