"""Adds ``provenance.task_settings`` to summaries written before the summary recorded it.

A setting whose default depends on the task (``low_level.action_scale``) is recorded in every
summary since the code after a4c153c, at the value the run used, so that
``torchrl_has.analysis.results`` groups runs by it. For older summaries the value is known from
their code: before d40c7cc the default was 0.5 on every task (a run that set it names it among
its differing settings); from d40c7cc on it is the task's
(:func:`torchrl_has.agents.has.skill_action_scale`). Flat learners have no such setting (``{}``).

    python task_settings.py SUMMARY.json ...   # rewrites the files in place
"""
import json
import sys

from torchrl_has.agents.has import skill_action_scale

# commits of the summaries in these folders, by when their default was set
BEFORE_TASK_DEFAULT = ("93c486d", "a82926a")
WITH_TASK_DEFAULT = ("a4c153c",)

for path in sys.argv[1:]:
    with open(path) as f:
        run = json.load(f)
    info = run["provenance"]
    if "task_settings" in info:
        continue
    commit = (info["code"]["commit"] or "")[:7]
    differing = info["settings_differing_from_defaults"]
    if not run["variant"].startswith("has"):
        task = {}
    elif "low_level.action_scale" in differing:
        task = {"low_level.action_scale": differing["low_level.action_scale"]}
    elif commit in BEFORE_TASK_DEFAULT:
        task = {"low_level.action_scale": 0.5}
    elif commit in WITH_TASK_DEFAULT:
        task = {"low_level.action_scale": skill_action_scale(run["task"])}
    else:
        raise SystemExit(f"{path}: code {commit!r} is not one this script knows the default of")
    info["task_settings"] = task
    with open(path, "w") as f:
        json.dump(run, f, indent=2)
    print(path, task)
