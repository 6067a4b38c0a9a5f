"""Tests for torchrl_has.analysis.tstep_distance and recipes/tstep_distance.py (paper Sec. 3.3)."""

from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from torchrl_has.analysis.tstep_distance import (
    PAPER_TABLE_1,
    DistanceEstimate,
    expected_distance,
    monte_carlo_distance,
    run_length_distribution,
    simulate_endpoints,
    simulate_paths,
)

REPO = Path(__file__).resolve().parents[1]
# W_3(1): mean distance of a 3-step unit planar walk (Borwein, Straub, Wan, Zudilin 2012),
# 3/16 2^(1/3) Gamma(1/3)^6 / pi^4 + 27/4 2^(2/3) Gamma(2/3)^6 / pi^4.
W3 = (
    3 / 16 * 2 ** (1 / 3) * math.gamma(1 / 3) ** 6 + 27 / 4 * 2 ** (2 / 3) * math.gamma(2 / 3) ** 6
) / math.pi**4


def test_ss2_t4_is_8_over_pi() -> None:
    est = expected_distance("SS", t=4, k=2)
    assert est.method == "exact" and est.stderr == 0.0
    assert est.value == pytest.approx(8 / math.pi, abs=1e-6)


def test_as2_t4_is_2_plus_4_over_pi() -> None:
    est = expected_distance("AS", t=4, k=2, p_keep=0.5)
    assert est.method == "exact"
    assert est.value == pytest.approx(2 + 4 / math.pi, abs=1e-6)


def test_three_runs_quadrature_matches_w3() -> None:
    # Exercises the 3-run quadrature (the most delicate exact path) against a closed form.
    assert expected_distance("RW", t=3).value == pytest.approx(W3, abs=1e-9)
    assert expected_distance("SS", t=6, k=2).value == pytest.approx(2 * W3, abs=1e-9)


@pytest.mark.parametrize("a,b", [(1, 1), (3, 1), (4, 2), (5, 1)])
def test_two_run_closed_form_matches_direct_integral(a: int, b: int) -> None:
    theta = (np.arange(200_000) + 0.5) / 200_000 * math.pi
    direct = np.mean(np.sqrt(a * a + b * b + 2 * a * b * np.cos(theta)))
    # SS(a) over t = a + b steps has runs (a, b) exactly when b <= a.
    assert expected_distance("SS", t=a + b, k=a).value == pytest.approx(direct, abs=1e-8)


def test_lattice_exact_by_hand() -> None:
    # Two unit steps on the 4-lattice: same (1/4) -> 2, opposite (1/4) -> 0,
    # perpendicular (1/2) -> sqrt 2.
    est = expected_distance("RW", t=2, directions=4)
    assert est.method == "exact"
    assert est.value == pytest.approx(0.5 + math.sqrt(2) / 2, abs=1e-12)
    # Arrival: 0 counts as 1 unit, sqrt 2 rounds up to 2.
    arrival = expected_distance("RW", t=2, directions=4, distance="arrival")
    assert arrival.value == pytest.approx(1.75)


@pytest.mark.parametrize(
    "scheduler,t,k,directions,distance",
    [
        ("SS", 4, 2, "continuous", "euclidean"),
        ("AS", 6, 2, "continuous", "euclidean"),
        ("AS", 6, 2, "continuous", "arrival"),
        ("DS", 3, 1, "continuous", "euclidean"),
        ("AS", 9, 3, "continuous", "euclidean"),
        ("AS", 6, 2, 4, "euclidean"),
        ("DS", 5, 1, 8, "arrival"),
        ("RW", 5, 1, 8, "euclidean"),
    ],
)
def test_monte_carlo_agrees_with_exact(
    scheduler: str, t: int, k: int, directions: str | int, distance: str
) -> None:
    exact = expected_distance(scheduler, t, k, 0.5, directions, distance)
    assert exact.method == "exact"
    mc = monte_carlo_distance(scheduler, t, k, 0.5, directions, distance, n_episodes=20_000, seed=1)
    assert mc.method == "monte_carlo" and mc.stderr > 0
    assert abs(mc.value - exact.value) < 4 * mc.stderr


def test_partly_sampled_estimate_agrees_with_simulation() -> None:
    # DS(1) at t=6 has structures with > 3 runs: exact part + sampled rest.
    est = expected_distance("DS", t=6, n_episodes=20_000, seed=2)
    assert est.method == "monte_carlo" and 0.0 < est.exact_mass < 1.0
    mc = monte_carlo_distance("DS", t=6, n_episodes=20_000, seed=3)
    assert abs(est.value - mc.value) < 4 * math.hypot(est.stderr, mc.stderr)


@pytest.mark.parametrize("scheduler", ["RW", "SS", "AS", "DS"])
@pytest.mark.parametrize("ordered", [True, False])
def test_run_length_distributions_are_distributions(scheduler: str, ordered: bool) -> None:
    for t in range(1, 10):
        for k in (1, 2, 3):
            dist = run_length_distribution(scheduler, t, k, p_keep=0.3, ordered=ordered)
            assert sum(p for p, _ in dist) == pytest.approx(1.0, abs=1e-12)
            assert all(p > 0 and sum(runs) == t and min(runs) >= 1 for p, runs in dist)
            assert len({runs for _, runs in dist}) == len(dist)


def test_as_run_lengths_explicit() -> None:
    # AS(2) over 5 steps: decisions at 0, 2, 4 (segments 2, 2, 1).
    p = 0.3
    got = dict((runs, prob) for prob, runs in run_length_distribution("AS", 5, 2, p_keep=p))
    want = {(2, 2, 1): (1 - p) ** 2, (4, 1): p * (1 - p), (2, 3): (1 - p) * p, (5,): p * p}
    assert got.keys() == want.keys()
    assert all(got[r] == pytest.approx(want[r]) for r in want)
    assert run_length_distribution("SS", 5, 2) == [(1.0, (2, 2, 1))]


def test_rw_equals_ss1() -> None:
    for t in (1, 3, 7):
        assert run_length_distribution("RW", t) == run_length_distribution("SS", t, k=1)
        assert expected_distance("RW", t, directions=4).value == pytest.approx(
            expected_distance("SS", t, k=1, directions=4).value, abs=1e-12
        )
    np.testing.assert_array_equal(
        simulate_endpoints("RW", 5, n_episodes=500, seed=4),
        simulate_endpoints("SS", 5, k=1, n_episodes=500, seed=4),
    )


@pytest.mark.parametrize("k", [1, 2, 3])
def test_adaptive_beats_static_for_t_greater_than_k(k: int) -> None:
    for t in range(k + 1, 3 * k + 1):  # <= 3 runs: exact on continuous directions
        adaptive = expected_distance("AS", t, k)
        static = expected_distance("SS", t, k)
        assert adaptive.is_exact and static.is_exact
        assert adaptive.value > static.value
        assert expected_distance("AS", t, k, distance="arrival").value > expected_distance(
            "SS", t, k, distance="arrival"
        ).value
    # Lattice, longer horizon, still exact.
    assert expected_distance("AS", 4 * k + 1, k, directions=4).value > expected_distance(
        "SS", 4 * k + 1, k, directions=4
    ).value
    # For t <= k both are a single straight run.
    assert expected_distance("AS", k, k).value == expected_distance("SS", k, k).value == k


@pytest.mark.parametrize("k,t", [(1, 3), (2, 5), (2, 6), (3, 7)])
def test_p_keep_extremes(k: int, t: int) -> None:
    assert run_length_distribution("AS", t, k, p_keep=0.0) == run_length_distribution("SS", t, k)
    for directions in ("continuous", 4):
        for distance in ("euclidean", "arrival"):
            ss = expected_distance("SS", t, k, 0.5, directions, distance)
            as0 = expected_distance("AS", t, k, 0.0, directions, distance)
            assert as0.value == pytest.approx(ss.value, abs=1e-12)
            as1 = expected_distance("AS", t, k, 1.0, directions, distance)
            assert as1.is_exact and as1.value == pytest.approx(t, abs=1e-12)
    np.testing.assert_array_equal(
        simulate_endpoints("AS", t, k, p_keep=0.0, n_episodes=300, seed=5),
        simulate_endpoints("SS", t, k, n_episodes=300, seed=5),
    )
    line = monte_carlo_distance("AS", t, k, p_keep=1.0, distance="arrival", n_episodes=300)
    assert line.value == pytest.approx(t) and line.stderr == pytest.approx(0.0, abs=1e-9)
    ends = simulate_endpoints("DS", t, p_keep=1.0, n_episodes=300)
    np.testing.assert_allclose(np.hypot(ends[:, 0], ends[:, 1]), t)


def test_simulate_paths_consistent_with_endpoints() -> None:
    paths = simulate_paths("AS", 6, 2, n_episodes=200, seed=6)
    assert paths.shape == (200, 7, 2)
    np.testing.assert_array_equal(paths[:, 0], 0.0)
    np.testing.assert_allclose(np.linalg.norm(np.diff(paths, axis=1), axis=2), 1.0)
    np.testing.assert_allclose(paths[:, -1], simulate_endpoints("AS", 6, 2, n_episodes=200, seed=6))
    lattice = simulate_endpoints("RW", 3, directions=4, n_episodes=200, seed=7)
    np.testing.assert_allclose(lattice, np.round(lattice), atol=1e-12)  # on Z^2


def test_large_structure_counts_fall_back_to_monte_carlo() -> None:
    est = expected_distance("DS", 12, max_structures=5, n_episodes=2_000)
    assert est.method == "monte_carlo" and est.exact_mass == 0.0
    est = expected_distance("RW", 6, directions=8, max_lattice_states=10, n_episodes=2_000)
    assert est.method == "monte_carlo"
    with pytest.raises(ValueError, match="max_outcomes"):
        run_length_distribution("DS", 12, max_outcomes=10)


@pytest.mark.parametrize(
    "kwargs,param",
    [
        ({"scheduler": "XS"}, "scheduler"),
        ({"scheduler": 3}, "scheduler"),
        ({"t": 0}, "t must"),
        ({"t": 2.5}, "t must"),
        ({"k": 0}, "k must"),
        ({"p_keep": -0.1}, "p_keep"),
        ({"p_keep": 1.5}, "p_keep"),
        ({"p_keep": float("nan")}, "p_keep"),
        ({"directions": "grid"}, "directions"),
        ({"directions": 1}, "directions"),
        ({"directions": 4.0}, "directions"),
        ({"distance": "manhattan"}, "distance"),
    ],
)
def test_bad_inputs_raise(kwargs: dict, param: str) -> None:
    args = {"scheduler": "AS", "t": 4, "k": 2, "p_keep": 0.5, "directions": "continuous"}
    args.update(kwargs)
    distance = args.pop("distance", "euclidean")
    with pytest.raises(ValueError, match=param):
        expected_distance(**args, distance=distance)
    with pytest.raises(ValueError, match=param):
        monte_carlo_distance(**args, distance=distance, n_episodes=10)
    if "distance" not in kwargs:
        with pytest.raises(ValueError, match=param):
            simulate_endpoints(**args, n_episodes=10)
    if not {"directions", "distance"} & kwargs.keys():
        run_args = {key: args[key] for key in ("scheduler", "t", "k", "p_keep")}
        with pytest.raises(ValueError, match=param):
            run_length_distribution(**run_args)


def test_error_message_lists_allowed_values() -> None:
    with pytest.raises(ValueError, match=r"\['RW', 'SS', 'AS', 'DS'\]"):
        expected_distance("foo", 4)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        expected_distance("AS", 4, p_keep=2)


def test_paper_table_and_estimate_format() -> None:
    assert PAPER_TABLE_1 == {
        ("AS", 2, 4): 2.77,
        ("AS", 2, 6): 3.45,
        ("SS", 2, 4): 2.52,
        ("SS", 2, 6): 2.88,
    }
    assert str(DistanceEstimate(8 / math.pi, 0.0, "exact")) == "2.5465 (exact)"
    assert "±" in DistanceEstimate(1.8, 0.01, "monte_carlo", 100, 0.0).format()


def test_recipe_writes_table_and_figure(tmp_path: Path) -> None:
    path = REPO / "recipes" / "tstep_distance.py"
    spec = importlib.util.spec_from_file_location("tstep_recipe", path)
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    episodes, seed = 300, 3
    argv = ["--out", str(tmp_path), "--episodes", str(episodes), "--seed", str(seed)]
    assert recipe.main(argv) == 0

    with open(tmp_path / "table1.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 * 2 * 2  # rows x t x distance
    assert {r["row"] for r in rows} >= {"RW", "SS(2)", "AS(2)", "DS(1)"}
    for r in rows:
        est = expected_distance(
            r["scheduler"], int(r["t"]), int(r["k"]), float(r["p_keep"]), r["directions"],
            r["distance"], n_episodes=episodes, seed=seed,
        )  # fmt: skip
        assert float(r["value"]) == pytest.approx(est.value, abs=1e-9)
        assert r["method"] == est.method
        key = (r["scheduler"], int(r["k"]), int(r["t"]))
        assert (float(r["paper"]) if r["paper"] else None) == PAPER_TABLE_1.get(key)
    cell = {(r["row"], r["t"], r["distance"]): r for r in rows}
    ss4 = cell[("SS(2)", "4", "euclidean")]
    assert float(ss4["value"]) == pytest.approx(8 / math.pi, abs=1e-6) and ss4["method"] == "exact"

    md = (tmp_path / "table1.md").read_text()
    assert "| AS(2) | 3.2732 exact" in md and "2.77" in md
    png = (tmp_path / "fig3_arrivals.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
