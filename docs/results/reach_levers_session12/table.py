"""One markdown row per lever: mean and terminal success (mean ± std over seeds), per seed
terminal and first evaluation >= 0.9, frames/s and wall clock.

    python table.py LABEL=GLOB[,GLOB...] [LABEL=GLOB ...]   # GLOBs match runs' summary JSONs
"""
import glob
import json
import statistics as st
import sys


def ms(xs):
    return f"{st.mean(xs):.2f} ± {st.stdev(xs) if len(xs) > 1 else 0.0:.2f}"


print("| row | seeds | mean success | terminal | terminal per seed | first evaluation ≥ 0.9 per seed | frames/s | wall clock per run |")
print("|---|---|---|---|---|---|---|---|")
for arg in sys.argv[1:]:
    label, pattern = arg.rsplit("=", 1)  # labels may hold "=", globs do not
    paths = [p for g in pattern.split(",") for p in glob.glob(g)]
    runs = sorted((json.load(open(p)) for p in paths), key=lambda j: j["seed"])
    if not runs:
        sys.exit(f"{label}: nothing matches {pattern}")
    first = []
    for j in runs:
        hit = next((e["frames"] for e in j["evals"] if e["eval/success_rate"] >= 0.9), None)
        first.append(f"{hit // 1000}k" if hit else "never")
    print(f"| {label} | {','.join(str(j['seed']) for j in runs)} "
          f"| {ms([j['mean_success_rate'] for j in runs])} | {ms([j['terminal_success_rate'] for j in runs])} "
          f"| {' / '.join('%.2f' % j['terminal_success_rate'] for j in runs)} | {' / '.join(first)} "
          f"| {min(j['fps'] for j in runs):.0f}-{max(j['fps'] for j in runs):.0f} "
          f"| {min(j['wall_clock_s'] for j in runs):.0f}-{max(j['wall_clock_s'] for j in runs):.0f} s |")
