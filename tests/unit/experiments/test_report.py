"""The tables render from the cell rows alone, and the targets read them right."""

from __future__ import annotations

import json
from pathlib import Path

from dgmem.ops.config import default_full_config
from dgmem.research.experiments.report import render

PPO_LR = default_full_config().experiment.ppo_lr


def test_a_ppo_row_at_another_learning_rate_is_a_sanity_row_not_a_table_cell(tmp_path: Path):
    per = [{"episode": i, "success": True, "spl": 0.5, "dts": 0.5, "steps": 9} for i in range(4)]
    for lr, s in ((PPO_LR, 0.55), (0.0, 0.35)):
        _row(tmp_path, "navigate", f"ppo_dense__studio__lr{lr:g}", method="ppo_dense",
             preset="studio", seed=0, steps=2000, success=s, spl=0.2, dts=2.0, ppo_lr=lr,
             per_episode=per)
    _row(tmp_path, "navigate", "dgmem__studio", method="dgmem", preset="studio", seed=0,
         steps=2000, success=0.8, spl=0.5, dts=1.0, per_episode=per)
    md = render(tmp_path).read_text()
    main, sanity = md.split("### Sanity checks")[0], md.split("### Sanity checks")[1]
    assert "0.55" in main and "0.35" not in main.split("## Navigation")[1].split("###")[0]
    assert "| studio | ppo_dense | the learner's (the paper's) | 2000 |" in sanity


def _row(tmp: Path, experiment: str, name: str, **row) -> None:
    d = tmp / experiment / "cells"
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{name}.json").write_text(json.dumps(row))


def test_tables_and_targets_from_rows(tmp_path: Path):
    for m, c in (("dgmem", 0.9), ("random", 0.5), ("straight", 0.6), ("rnd", 0.7), ("dp", 0.4)):
        _row(tmp_path, "explore", f"{m}__villa", method=m, preset="villa", seed=0,
             steps=1000, coverage=c, curve=[[0, 0.0], [1000, c]],
             **({"ppo_lr": PPO_LR} if m in ("rnd", "dp") else {}))
    _row(tmp_path, "explore", "random__manor", method="random", preset="manor", seed=0,
         steps=1000, coverage=0.3, curve=[[0, 0.0], [1000, 0.3]])
    _row(tmp_path, "explore", "dgmem__manor", method="dgmem", preset="manor", seed=0,
         steps=1000, coverage=0.2, curve=[[0, 0.0], [1000, 0.2]])
    for m, c in (("dgmem", 0.5), ("random", 0.6), ("straight", 0.7), ("rnd", 0.4), ("dp", 0.3)):
        _row(tmp_path, "explore", f"{m}__loft", method=m, preset="loft", seed=0,
             steps=1000, coverage=c, curve=[[0, 0.0], [1000, c]],
             **({"ppo_lr": PPO_LR} if m in ("rnd", "dp") else {}))
    for m, s in (("dgmem", 0.8), ("bc", 0.3), ("dagger", 0.82), ("ppo_dense", 0.1),
                 ("ppo_sparse", 0.0)):
        _row(tmp_path, "navigate", f"{m}__studio", method=m, preset="studio", seed=0,
             steps=2000, success=s, spl=s / 2, dts=1.0, success_ci95=[0.1, 0.9],
             **({"ppo_lr": PPO_LR} if m.startswith("ppo") else {}))
    for tau, s in ((0.0, 0.8), (0.3, 0.77)):
        _row(tmp_path, "noise", f"dgmem__studio__reading-t{tau}", method="dgmem",
             preset="studio", seed=0, steps=2000, model="reading", tau=tau, success=s,
             spl=0.5, dts=1.0)
    md = render(tmp_path).read_text()
    assert "| villa | **0.900** | 0.700 | 0.400 | 0.600 | 0.500 | 1000 |" in md
    assert "exploration, villa: DGMem 0.900 ahead of dp 0.400, random 0.500, rnd 0.700, " \
           "straight 0.600" in md
    assert "exploration, manor: DGMem 0.200 NOT ahead: behind random 0.300 (3 baselines " \
           "missing)" in md
    assert "exploration, loft: DGMem 0.500 NOT ahead: behind random 0.600, straight 0.700; " \
           "ahead of dp 0.300, rnd 0.400" in md
    assert "navigation, studio: DGMem success 0.80 ahead of bc, ppo_dense, ppo_sparse; " \
           "dagger 0.82" in md
    assert "against dagger, mean over the houses it ran (studio): DGMem 0.80, dagger 0.82 " \
           "(target: ahead or within 0.05: met)" in md
    assert "noise, studio, reading: tau 0.3 costs 3 points" in md
    assert "0.58 / 0.54 / 2.07" in md                       # the paper's DGMem row
    assert (tmp_path / "plots" / "coverage.png").is_file()
    assert (tmp_path / "plots" / "navigate.png").is_file()
    assert (tmp_path / "plots" / "noise.png").is_file()


def test_the_noise_table_takes_tau_0_from_the_navigation_run_of_the_same_key(tmp_path: Path):
    _row(tmp_path, "navigate", "dgmem__studio", method="dgmem", preset="studio", seed=0,
         steps=2000, success=0.9, spl=0.6, dts=0.5)
    _row(tmp_path, "noise", "dgmem__studio__reading-t0.3", method="dgmem", preset="studio",
         seed=0, steps=2000, model="reading", tau=0.3, success=0.5, spl=0.3, dts=2.0)
    md = render(tmp_path).read_text()
    assert "| studio | reading | 0.90 / 0.60 / 0.50 | 0.50 / 0.30 / 2.00 |" in md
    assert "noise, studio, reading: tau 0.3 costs 40 points" in md


def test_success_by_distance_comes_from_the_episodes_of_the_shipped_set():
    """A baseline row has only per-episode outcomes: its bins come from the house's episode
    set; DGMem's row carries its evaluation's own by_range."""
    from dgmem.navigation.episodes import EPISODE_DIR
    from dgmem.research.experiments.report import range_table
    eps = json.loads((EPISODE_DIR / "studio.json").read_text())["episodes"]
    near = [i for i, e in enumerate(eps) if e["range"] == "1-3m"]
    per = [{"episode": i, "success": i in near[:3]} for i in range(len(eps))]
    rows = [{"preset": "studio", "method": "bc", "per_episode": per},
            {"preset": "studio", "method": "dgmem",
             "by_range": {"1-3m": {"success": 0.5}, "3-5m": {"success": 0.25}}}]
    lines = range_table(rows)
    near_row = next(x for x in lines if x.startswith("| studio | 1-3m |"))
    assert near_row == f"| studio | 1-3m | 0.50 | {3 / len(near):.2f} |"
    far_row = next(x for x in lines if x.startswith("| studio | 5-8m |"))
    assert far_row == "| studio | 5-8m | – | 0.00 |"


def test_a_baseline_trained_on_near_goals_is_a_sanity_row_not_a_table_cell(tmp_path: Path):
    per = [{"episode": i, "success": i % 2 == 0, "spl": 0.0, "dts": 1.0, "steps": 9}
           for i in range(6)]
    _row(tmp_path, "navigate", "ppo_dense__studio", method="ppo_dense", preset="studio",
         seed=0, steps=2000, success=0.2, spl=0.1, dts=2.0, per_episode=per, ppo_lr=PPO_LR)
    _row(tmp_path, "navigate", "random__studio", method="random", preset="studio", seed=0,
         steps=2000, success=0.3, spl=0.1, dts=2.0, per_episode=per)
    _row(tmp_path, "navigate", "ppo_dense__studio__pairs1-2", method="ppo_dense",
         preset="studio", seed=0, steps=2000, success=0.6, spl=0.4, dts=1.0,
         train_distance_bins=[1.0, 2.0], per_episode=[{**e, "success": True} for e in per],
         ppo_lr=PPO_LR,
         train={"train_success_first100": 0.3, "train_success_last100": 0.9,
                "train_steps_first100": 180.0, "train_steps_last100": 12.4,
                "train_shortest_moves_mean": 6.04})
    md = render(tmp_path).read_text()
    table = md.split("### Navigation success by start-goal distance")[0]
    assert "| studio | 2000 | 0.20" in table          # the main cell is the plain one
    sanity = md.split("### Sanity checks")[1].split("\n## ")[0]
    assert f"| studio | ppo_dense | {PPO_LR:g} | 2000 | 1, 2 | 0.30 → 0.90 | 180 → 12 (6.0) | " \
           "0.60 (1-3m: 1.00) | 0.50 |" in sanity


def test_a_cell_of_several_seeds_shows_their_mean_and_range(tmp_path: Path):
    for seed, s in ((0, 0.86), (1, 0.88), (2, 0.83)):
        _row(tmp_path, "navigate", f"dgmem__studio__s{seed}", method="dgmem", preset="studio",
             seed=seed, steps=2000, success=s, spl=0.6, dts=0.6, success_ci95=[0.7, 0.9])
    md = render(tmp_path).read_text()
    assert "| studio | 2000 | 0.86 (3 seeds: 0.83-0.88) / 0.60 / 0.60 |" in md


def test_ppo_point_is_a_sanity_row_even_on_the_episode_sets_ranges(tmp_path: Path):
    per = [{"episode": i, "success": True, "spl": 0.5, "dts": 0.5, "steps": 9} for i in range(4)]
    _row(tmp_path, "navigate", "ppo_point__studio", method="ppo_point", preset="studio", seed=0,
         steps=2000, success=0.9, spl=0.5, dts=0.5, per_episode=per,
         train={"train_success_first100": 0.5, "train_success_last100": 0.9})
    _row(tmp_path, "navigate", "random__studio", method="random", preset="studio", seed=0,
         steps=2000, success=0.3, spl=0.1, dts=2.0, per_episode=per)
    md = render(tmp_path).read_text()
    assert "ppo_point" not in md.split("### Sanity checks")[0]
    sanity = md.split("### Sanity checks")[1].split("\n## ")[0]
    assert "| studio | ppo_point | the learner's (the paper's) | 2000 | the episode set's | " \
           "0.50 → 0.90 | – |" in sanity


def test_a_curiosity_cell_is_its_better_rate_where_it_ran_at_two(tmp_path: Path):
    """RND / DP ran at the PPO baselines' rate and at the learner's (__lr0): the table takes
    the one that covered more (the baselines' favour), marks the learner's (†), and a table
    beside shows both rates; a row at any other rate is not a table cell."""
    for name, m, p, lr, c in (("rnd__villa__lr0", "rnd", "villa", 0.0, 0.61),
                              ("rnd__villa", "rnd", "villa", PPO_LR, 0.83),
                              ("dp__villa__lr0", "dp", "villa", None, 0.52),
                              ("dp__villa", "dp", "villa", PPO_LR, 0.40),
                              ("dp__villa__lr0.5", "dp", "villa", 0.5, 0.99),
                              ("rnd__manor__lr0", "rnd", "manor", 0.0, 0.44)):
        _row(tmp_path, "explore", name, method=m, preset=p, seed=0, steps=1000, coverage=c,
             curve=[[0, 0.0], [1000, c]], **({} if lr is None else {"ppo_lr": lr}))
    # a second seed at the baselines' rate only: the rate is chosen on seed 0, which both ran
    # (0.83 against 0.61), and the cell is then that rate's mean over its two seeds
    _row(tmp_path, "explore", "rnd__villa__s1", method="rnd", preset="villa", seed=1,
         steps=1000, coverage=0.21, curve=[[0, 0.0], [1000, 0.21]], ppo_lr=PPO_LR)
    for p, c in (("villa", 0.9), ("manor", 0.5)):
        _row(tmp_path, "explore", f"dgmem__{p}", method="dgmem", preset=p, seed=0,
             steps=1000, coverage=c, curve=[[0, 0.0], [1000, c]])
    md = render(tmp_path).read_text()
    table = md.split("## Exploration")[1].split("###")[0]
    assert "| villa | **0.900** | 0.520 (2) | 0.520 † | 1000 |" in table
    assert "| manor | **0.500** | 0.440 † | – | 1000 |" in table
    assert "0.610" not in table and "0.400" not in table and "0.990" not in table
    rates = md.split("### The curiosity baselines' PPO rate")[1].split("##")[0]
    assert "| villa | rnd | 0 | 0.610 | 0.830 | – |" in rates
    assert "| villa | dp | 0 | 0.520 | 0.400 | 0.990 |" in rates
    assert "manor" not in rates                   # one rate only: nothing to compare
    assert "exploration, villa: DGMem 0.900 ahead of dp 0.520, rnd 0.520" in md


def test_coverage_along_the_run_is_read_off_each_curve_at_its_budgets_fractions(tmp_path: Path):
    from dgmem.research.experiments.report import ALONG, coverage_at
    assert ALONG == (0.2, 0.5)
    fast = [[0, 0.0], [1000, 0.5], [2000, 0.7], [5000, 0.8], [10000, 0.9]]
    slow = [[0, 0.0], [1000, 0.1], [2000, 0.2], [5000, 0.6], [10000, 0.95]]
    assert coverage_at(fast, 2000) == 0.7 and coverage_at(fast, 2500) == 0.7
    assert coverage_at(fast, 999) == 0.0 and coverage_at(slow, 10000) == 0.95
    for m, c in (("straight", fast), ("dgmem", slow)):
        _row(tmp_path, "explore", f"{m}__loft", method=m, preset="loft", seed=0,
             steps=10000, coverage=c[-1][1], curve=c)
    md = render(tmp_path).read_text()
    along = md.split("### Exploration along the run")[1].split("\n#")[0]
    # DGMem ends ahead, but straight covered the house sooner: the table says both
    assert "| loft | **0.950** | 0.900 | 10000 |" in md
    assert "| loft | 2000 | 0.200 | **0.700** |" in along
    assert "| loft | 5000 | 0.600 | **0.800** |" in along


def test_the_noise_plot_has_a_line_per_house_and_model_in_tau_order(tmp_path: Path):
    from dgmem.research.experiments.report import _noise_curves
    rows = [{"preset": "studio", "model": "reading", "tau": t, "success": s}
            for t, s in ((0.3, 0.5), (0.0, 0.9), (0.1, 0.8), (0.1, 0.6))]
    rows.append({"preset": "studio", "model": "drift", "tau": 0.3, "success": 0.1})
    curves = _noise_curves(rows)
    assert curves[("studio", "reading")] == [(0.0, 0.9), (0.1, 0.7), (0.3, 0.5)]
    assert curves[("studio", "drift")] == [(0.3, 0.1)]
    assert _noise_curves([]) == {}


def _eps(successes: list[int], first: int = 0) -> list[dict]:
    return [{"episode": first + i, "success": bool(x), "spl": 0.5 * x, "dts": 1.0, "steps": 9}
            for i, x in enumerate(successes)]


def test_dgmem_against_a_baseline_is_paired_by_episode_and_weighs_houses_equally(tmp_path):
    from dgmem.research.experiments.report import paired_difference
    rows = [
        # house A: DGMem's episode 4 has no partner and is left out
        {"method": "dgmem", "preset": "studio", "seed": 0, "per_episode": _eps([1, 1, 0, 1, 1])},
        {"method": "dagger", "preset": "studio", "seed": 0, "per_episode": _eps([0, 1, 0, 1])},
        # house B: two DAgger seeds, averaged per episode (0.5, 0)
        {"method": "dgmem", "preset": "loft", "seed": 0, "per_episode": _eps([1, 1])},
        {"method": "dagger", "preset": "loft", "seed": 0, "per_episode": _eps([1, 0])},
        {"method": "dagger", "preset": "loft", "seed": 1, "per_episode": _eps([0, 0])},
        # a house DGMem did not run is not compared
        {"method": "dagger", "preset": "manor", "seed": 0, "per_episode": _eps([1, 1])},
    ]
    d, half, houses, episodes = paired_difference(rows, "dagger")
    # houses: mean differences 0.25 and 0.75; variances of the means 0.25/4 and 0.125/2
    assert (houses, episodes) == (2, 6)
    assert abs(d - 0.5) < 1e-12
    assert abs(half - 1.96 * (0.0625 + 0.0625) ** 0.5 / 2) < 1e-12
    assert paired_difference(rows, "bc") is None
    for r in rows:
        name = f"{r['method']}__{r['preset']}__s{r['seed']}"
        _row(tmp_path, "navigate", name, steps=2000, success=0.5, spl=0.2, dts=1.0, **r)
    md = render(tmp_path).read_text()
    assert "| dagger | 2 | 6 | +0.50 [+0.15, +0.85] |" in md
