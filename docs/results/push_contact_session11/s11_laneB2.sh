#!/bin/bash
# session 11, lane B (2): after action_scale=0.35 seed 3: fresh-clone CI of main, then seed 4, then
# has with env.reward=contact on FetchPush 200k seed 0 (code20 = 58e423b; resumable, stopped at the session's end)
while pgrep -f "out /work/runs/i12/as035 " >/dev/null; do sleep 10; done
rm -rf /tmp/ci && git clone -q /work/main /tmp/ci && cd /tmp/ci && git log --oneline -1 && (time timeout 1500 .ci/run) > /work/runs/s11/ci.log 2>&1
cd /work/code18
export PYTHONPATH=/work/code18 OMP_NUM_THREADS=1 MUJOCO_GL=egl WANDB_MODE=offline
/work/main/.venv/bin/python recipes/sweep.py --engine process --variants has --seeds 4 --jobs 1 --out /work/runs/i12/as035 env.task=FetchReach collector.total_frames=30000 low_level.action_scale=0.35
cd /work/code20
export PYTHONPATH=/work/code20
/work/main/.venv/bin/python recipes/sweep.py --engine process --variants has --seeds 0 --jobs 1 --out /work/runs/push_contact env.task=FetchPush collector.total_frames=200000 env.reward=contact
