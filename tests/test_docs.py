"""The README's example runs as written, and the recipe's config agrees with the code's defaults."""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import yaml

from hydra import compose, initialize_config_dir

from torchrl_has.agents import ALGORITHMS
from torchrl_has.train import TrainConfig
from torchrl_has.train.config import RETIRED

ROOT = Path(__file__).resolve().parents[1]


def _readme_example() -> dict:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = next(b for b in blocks if "TransitionBuilder" in b)
    namespace: dict = {}
    exec(compile(example, "README.md", "exec"), namespace)
    return namespace


def _make_train_config():
    """The settings ``make train`` runs (``recipes/train.py`` with no arguments)."""
    sys.path.insert(0, str(ROOT / "recipes"))
    from utils import load_config

    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        return load_config(compose("config")).train_config()


def test_readme_composition_example_runs():
    namespace = _readme_example()
    low, high = namespace["low"], namespace["high"]
    assert low.numel() > 0 and high.numel() > 0
    assert "option_end" in low["next"].keys()


def test_the_readme_example_builds_the_scheduler_make_train_runs():
    """Its options, decisions, Eq. 4's beta, Eq. 8's incentive and Eq. 6's target as ``make
    train``'s agent has them; T of Eq. 8 is each run's own budget, and the critic's
    displacement input belongs to the discriminator's anchored skills, not to the scheduler."""
    from torchrl_has.train import make_agent, make_train_env
    from torchrl_has.transforms import OptionScheduler

    example = _readme_example()
    cfg = _make_train_config()
    env = make_train_env(cfg, seed=0, num_envs=1)
    try:
        agent = make_agent(env, cfg)
        ours = next(t for t in env.transform if isinstance(t, OptionScheduler))
    finally:
        env.close()
    theirs = next(t for t in example["env"].transform if isinstance(t, OptionScheduler))
    assert (theirs.option_dim, theirs.k, theirs.discrete) == (ours.option_dim, ours.k, ours.discrete)
    a, b = example["termination"], agent.termination
    for name in ("mode", "eta", "ell", "incentive_sign", "temperature", "eval_switch"):
        assert getattr(a, name) == getattr(b, name), name
    assert (a.eta, a.ell, a.incentive_sign) == (1.0, 0.8, 1)  # the configured ones, not the paper's
    assert type(a.gap_scale) is type(b.gap_scale)
    assert (a.gap_scale.rate, a.gap_scale.floor) == (b.gap_scale.rate, b.gap_scale.floor)
    assert a.gap_scale is example["high_loss"].gap_scale and b.gap_scale is agent.high_loss.gap_scale
    la, lb = example["high_loss"], agent.high_loss
    assert (la.temperature, la.keeps_options) == (lb.temperature, lb.keeps_options)
    assert (la.target_incentive is None) == (lb.target_incentive is None)
    assert la.target_incentive() == lb.target_incentive()  # at t = 0
    assert example["builder"].k == agent.builder.k
    assert example["builder"].cut_segments == agent.config.scheduler.cut_segments


def test_the_recipe_config_holds_no_value_and_composes_the_dataclass_defaults():
    cfg = yaml.safe_load((ROOT / "recipes" / "config.yaml").read_text())
    assert set(cfg) == {"defaults", "hydra"}  # every value is a dataclass default
    sys.path.insert(0, str(ROOT / "recipes"))
    from utils import load_config

    with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
        has = load_config(compose("config", overrides=["variant=has"]))
    assert has.train_config() == TrainConfig()
    for variant in sorted(p.stem for p in (ROOT / "recipes" / "variant").glob("*.yaml")):
        with initialize_config_dir(str(ROOT / "recipes"), version_base="1.3"):
            composed = compose("config", overrides=[f"variant={variant}"], return_hydra_config=True)
        # each variant loads its algorithm's sections
        assert composed.hydra.runtime.choices["algorithm"] == composed.algorithm, variant


# --- The record's links, folders and commands -------------------------------------------------

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RESULTS_DIR = ROOT / "docs" / "results"
FOLDER_READMES = sorted(RESULTS_DIR.glob("*/README.md"))
FENCE = re.compile(r"```.*?```", flags=re.S)
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^)\s]+)\)")
RECIPE = re.compile(r"(?<![\w/])((?:recipes|benchmarks)/[\w/]+\.py)")
OVERRIDE = re.compile(r"^\+?([A-Za-z_][\w.]*)=")
# a folder of docs/results named by its experiment: reach30k_..., push200k_..., pointmass_...
FOLDER_NAME = re.compile(r"^(?:reach\d*k?|push\d*k?|pointmass|suite\d*k?)_[a-z0-9_]+$")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]{2,}|`", "", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", path.read_text()).splitlines():
        m = re.match(r"#{1,6}\s+(.*)", line)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(path: Path) -> list[str]:
    """Relative links and images of one markdown file that name no file, or no heading."""
    bad = []
    for target in LINK.findall(FENCE.sub("", path.read_text())):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        name, _, anchor = target.partition("#")
        dest = (path.parent / name).resolve() if name else path
        if not dest.exists():
            bad.append(f"{path.name}: {target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{path.name}: {target} (no such heading)")
    return bad


def cited_folders(path: Path) -> set[str]:
    """docs/results folders a document names, by path or by their bare name in code."""
    text = path.read_text()
    names = {m for m in re.findall(r"(?<![\w/])(?:docs/)?results/([A-Za-z0-9_.-]+)", text)}
    if path.parent.parent == RESULTS_DIR:  # a folder's README names its neighbours as ../NAME
        names |= set(re.findall(r"\.\./([A-Za-z0-9_.-]+)", text))
    for code in re.findall(r"`([^`]+)`", FENCE.sub("", text)):
        first = code.strip().split("/")[0]
        if FOLDER_NAME.match(first):
            names.add(first)
    return {n for n in names if "." not in n}  # results.csv, results.md: a sweep's own files


def commands(text: str) -> list[str]:
    """Every command line that runs a recipe or a benchmark, continuation lines joined."""
    text = text.replace("\\\n", " ")
    pieces = []
    for block in re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S):
        pieces += block.splitlines()
    rest = FENCE.sub("", text)
    pieces += [" ".join(span.split()) for span in re.findall(r"`([^`]+)`", rest)]
    pieces += re.sub(r"`[^`]+`", "", rest).splitlines()  # indented blocks and plain prose
    out = []
    for piece in pieces:
        piece = piece.split(" #")[0]
        for m in RECIPE.finditer(piece):
            out.append(re.split(r";|&&|\|", piece[m.start():])[0].strip())
    return out


def config_keys() -> set[str]:
    """Every key of the recipe's config, each algorithm's sections included."""
    sys.path.insert(0, str(ROOT / "recipes"))
    from utils import RecipeConfig

    keys = set()

    def walk(node, prefix):
        for key, value in node.items():
            keys.add(prefix + str(key))
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")

    for name in ALGORITHMS:
        walk(dataclasses.asdict(RecipeConfig(algorithm=name)), "")
    return keys


def bad_overrides(command: str, keys: set[str], text: str = "") -> list[str]:
    """The override keys of ``command`` that are no setting; a retired one passes where
    ``text`` (the document citing it) names the commit it was retired after."""
    recipe, tokens = RECIPE.match(command).group(1), command.split()[1:]
    if recipe not in ("recipes/train.py", "recipes/sweep.py"):
        return []
    bad = []
    for token in tokens:
        token = token.strip("[]()`'\",")
        m = OVERRIDE.match(token)
        if not m or token.startswith("+"):
            continue
        key = m.group(1)
        if key == "variant" or key.startswith("hydra.") or key in keys:
            continue
        if key in RETIRED and f"retired after commit {RETIRED[key].last_commit}" in " ".join(text.split()):
            continue
        bad.append(f"{key} in: {command}")
    return bad


def test_readme_is_at_most_200_lines():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


def test_every_relative_link_and_image_resolves():
    bad = [b for path in DOCS + FOLDER_READMES for b in broken_links(path)]
    assert not bad, "\n".join(bad)


def test_every_cited_results_folder_exists():
    bad = [f"{path.name}: results/{name}" for path in DOCS + FOLDER_READMES
           for name in sorted(cited_folders(path)) if not (RESULTS_DIR / name).is_dir()]
    assert not bad, "\n".join(bad)


def test_every_results_folder_says_how_it_was_made():
    for folder in sorted(p for p in RESULTS_DIR.iterdir() if p.is_dir()):
        text = (folder / "README.md").read_text()
        assert re.search(r"\b[0-9a-f]{7}\b", text), f"{folder.name}: no code commit"
        assert RECIPE.search(text) or "python " in text, f"{folder.name}: no command"


def test_cited_commands_name_recipes_and_settings_that_exist():
    keys = config_keys()
    cited = [(c, path.read_text()) for path in DOCS + FOLDER_READMES for c in commands(path.read_text())]
    assert len(cited) > 20  # the parser finds the record's commands
    missing = sorted({r for r in (RECIPE.match(c).group(1) for c, _ in cited) if not (ROOT / r).exists()})
    assert not missing, missing
    bad = [b for c, text in cited for b in bad_overrides(c, keys, text)]
    assert not bad, "\n".join(bad)


def test_the_checks_catch_what_they_are_for(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\n[ok](#title) [gone](nowhere.md) [anchor](#none) ![img](x.png)\n"
                   "`recipes/train.py scheduler.kk=3 env.task=FetchPush +extra=1 variant=has`\n")
    assert len(broken_links(doc)) == 3
    keys = config_keys()
    (cmd,) = commands(doc.read_text())
    assert bad_overrides(cmd, keys) == [f"scheduler.kk in: {cmd}"]
    retired = next(iter(RETIRED))
    cmd = f"recipes/train.py {retired}=1"
    assert bad_overrides(cmd, keys) == [f"{retired} in: {cmd}"]
    assert bad_overrides(cmd, keys, f"retired after commit {RETIRED[retired].last_commit}") == []
    assert slug("Fig. 4: HAS against the baselines") == "fig-4-has-against-the-baselines"
    assert slug("The library's own decisions") == "the-librarys-own-decisions"
