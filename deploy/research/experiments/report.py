"""Tables and plots of the experiment cells: ``<results>/results.md`` and ``<results>/plots/``.

Rendered from the cell rows alone (``<results>/<experiment>/cells/*.json``), so a table is
always what the rows say, whichever session or machine produced them. Beside our numbers:
the paper's (DGMem.tex Table II, means over its eight Gibson scenes; the pose-noise table).
Plots are drawn with matplotlib (Agg, files only).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from dgmem.research.experiments.navigate import (
    CURIOSITY_METHODS,
    PPO_METHODS,
    SANITY_ONLY,
    default_ppo_lr,
)
from dgmem.services.actor.sim.presets import PRESETS
from dgmem.services.learner.checkpoint import atomic_write

# DGMem.tex Table II, mean over its eight scenes (success, SPL, distance to goal); "-" cells of
# the sparse row (no success) count as SPL 0 and are left out of the distance mean.
PAPER_NAV = {"bc": (0.191, 0.376, 4.65), "dagger": (0.350, 0.558, 3.17),
             "ppo_dense": (0.100, 0.273, 5.32), "ppo_sparse": (0.004, 0.006, 5.06),
             "dgmem": (0.579, 0.541, 2.07), "random": (math.nan, math.nan, math.nan)}
# DGMem.tex, "Ablation Study on Pose Estimation Error" (success %, SPL %, distance)
PAPER_NOISE = {0.1: (55.0, 52.1, 2.29), 0.2: (54.6, 51.6, 2.46), 0.3: (51.7, 49.1, 2.57)}
EXPLORE_ORDER = ("dgmem", "rnd", "dp", "straight", "random")
# the five largest presets by rooms (loft and townhouse tie at six): the exploration claim
LARGEST = ("manor", "villa", "cottage", "townhouse", "loft")
NAV_ORDER = ("dgmem", "dagger", "bc", "ppo_dense", "ppo_sparse", "random")
# where along its budget the exploration table also reads each curve: "at equal steps" holds
# along the run, not only at its end, where the small houses are all nearly covered
ALONG = (0.2, 0.5)


def load_rows(results: Path, experiment: str) -> list[dict[str, Any]]:
    rows = []
    for p in sorted((Path(results) / experiment / "cells").glob("*.json")):
        try:
            rows.append(json.loads(p.read_text()))
        except (OSError, ValueError):
            continue                      # a row being written by another runner
    return rows


def _preset_order(presets: set[str]) -> list[str]:
    known = [p for p in PRESETS if p in presets]
    return known + sorted(presets - set(known))


def _mean(xs: list[float]) -> float:
    xs = [x for x in xs if isinstance(x, (int, float)) and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else math.nan


def _fmt(x: float, nd: int = 2) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{nd}f}"


def _grouped(rows: list[dict[str, Any]], order: tuple[str, ...]
             ) -> tuple[dict[tuple[str, str], list[dict[str, Any]]], list[str]]:
    """The rows by (house, method), and the methods of ``order`` that have any."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[(r["preset"], r["method"])].append(r)
    return by, [m for m in order if any(k[1] == m for k in by)]


def explore_main(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], set[tuple[str, str]]]:
    """The exploration rows the table, the targets and the curves use, and the (house,
    method) pairs among them that ran at the learner's rate. A curiosity baseline (RND, DP)
    may have run at two PPO rates: the PPO baselines' (``experiment.ppo_lr``'s default) and
    the learner's (the paper's, ``__lr0``; every curiosity row before 2026-12-23). Neither
    explores more in every house, so each (house, method) gets the rate whose rows cover
    more on the seeds both ran: the baselines' favour, since the claim is DGMem ahead of them.
    The table then shows that rate's mean over all its seeds. Rows at any other rate are in
    :func:`curiosity_rate_table` only."""
    dflt = default_ppo_lr()
    groups: dict[tuple[str, str], dict[float, list[dict[str, Any]]]] = defaultdict(
        lambda: defaultdict(list))
    main, old = [], set()
    for r in rows:
        if r["method"] not in CURIOSITY_METHODS:
            main.append(r)
        elif _ppo_lr(r) in (dflt, 0.0):
            groups[(r["preset"], r["method"])][_ppo_lr(r)].append(r)
    for key, by_lr in groups.items():
        # judged on the seeds both rates ran, so one rate's extra seeds do not decide it
        shared = set.intersection(*({r["seed"] for r in rs} for rs in by_lr.values()))

        score = {x: _mean([r["coverage"] for r in
                           ([r for r in rs if r["seed"] in shared] or rs)])
                 for x, rs in by_lr.items()}
        lr = max(by_lr, key=lambda x: (score[x], x))
        main += by_lr[lr]
        if lr == 0.0:
            old.add(key)
    return main, old


def explore_table(rows: list[dict[str, Any]], old: set[tuple[str, str]] | None = None
                  ) -> list[str]:
    """Coverage per house and method; ``old``: cells at the learner's rate (marked †)."""
    old = old or set()
    if not rows:
        return []
    by, methods = _grouped(rows, EXPLORE_ORDER)
    presets = _preset_order({k[0] for k in by})
    out = ["## Exploration: coverage at equal steps", "",
           "Share of the house's reachable 0.25 m cells visited by any robot after the cell's "
           "budget (mean over seeds; seeds and steps per cell in brackets). Paper: DGMem "
           "ahead of every baseline, \"especially in complicated scenarios\". RND and DP "
           f"train their policy with PPO at the PPO baselines' rate ({default_ppo_lr():g}, "
           "`experiment.ppo_lr`) or the learner's (the paper's, marked †); where both ran, "
           "the cell is the rate that covered more (the baselines' favour; both below, "
           "\"The curiosity baselines' PPO rate\").", "",
           "| house | " + " | ".join(methods) + " | budget |",
           "|---" * (len(methods) + 2) + "|"]
    for p in presets:
        cells, budget = [], set()
        best = max((_mean([r["coverage"] for r in by[(p, m)]]) for m in methods
                    if by.get((p, m))), default=math.nan)
        for m in methods:
            rs = by.get((p, m), [])
            v = _mean([r["coverage"] for r in rs])
            budget |= {r["steps"] for r in rs}
            s = _fmt(v, 3) + (f" ({len(rs)})" if len(rs) > 1 else "")
            s = f"**{s}**" if rs and math.isclose(v, best) else s
            cells.append(s + (" †" if (p, m) in old else ""))
        out.append(f"| {p} | " + " | ".join(cells) + f" | {', '.join(map(str, sorted(budget)))} |")
    out.append("")
    return out


def coverage_at(curve: list[list[float]], step: float) -> float:
    """The coverage of a curve at ``step``: its last sample at or before it (coverage only
    grows, and the curve is sampled every ``experiment.coverage_every`` steps)."""
    v = 0.0
    for s, c in curve:
        if s > step:
            break
        v = float(c)
    return v


def along_table(rows: list[dict[str, Any]], old: set[tuple[str, str]] | None = None
                ) -> list[str]:
    """Coverage at :data:`ALONG` fractions of each cell's budget, read off its curve: the
    paper's figure is curves, and a method that covers a house sooner explores better even
    where every method has nearly covered it by the end."""
    old = old or set()
    if not rows:
        return []
    by, methods = _grouped(rows, EXPLORE_ORDER)
    out = ["### Exploration along the run", "",
           "Coverage at " + " and ".join(f"{f:.0%}" for f in ALONG) + " of each cell's budget "
           "(the same cells as above, read off their curves; mean over seeds).", "",
           "| house | steps | " + " | ".join(methods) + " |",
           "|---" * (len(methods) + 2) + "|"]
    for p in _preset_order({k[0] for k in by}):
        for f in ALONG:
            vals = {m: _mean([coverage_at(r["curve"], f * r["steps"])
                              for r in by.get((p, m), [])]) for m in methods}
            steps = sorted({round(f * r["steps"]) for m in methods for r in by.get((p, m), [])})
            best = max((v for v in vals.values() if math.isfinite(v)), default=math.nan)
            cells = [(f"**{_fmt(v, 3)}**" if math.isclose(v, best) else _fmt(v, 3))
                     + (" †" if (p, m) in old and math.isfinite(v) else "")
                     for m, v in vals.items()]
            out.append(f"| {p} | {', '.join(map(str, steps))} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def curiosity_rate_table(rows: list[dict[str, Any]]) -> list[str]:
    """RND and DP at each PPO learning rate they ran at, where they ran at more than one:
    what the rate changed. Only the seeds (and budgets) that ran at more than one rate are
    compared, so a column's extra seeds do not stand against another column's one."""
    runs: dict[tuple[str, str, int, int], dict[float, list[float]]] = defaultdict(
        lambda: defaultdict(list))
    for r in rows:
        if r["method"] in CURIOSITY_METHODS:
            runs[(r["preset"], r["method"], r["seed"], r["steps"])][_ppo_lr(r)].append(
                r["coverage"])
    both: dict[tuple[str, str], dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    seeds: dict[tuple[str, str], set[int]] = defaultdict(set)
    for (p, m, seed, _), v in runs.items():
        if len(v) > 1:
            seeds[(p, m)].add(seed)
            for lr, cs in v.items():
                both[(p, m)][lr] += cs
    if not both:
        return []
    rates = sorted({lr for v in both.values() for lr in v})
    name = {0.0: "the learner's (the paper's)"}
    out = ["### The curiosity baselines' PPO rate", "",
           "Coverage of RND and DP where they ran at more than one PPO learning rate "
           "(same house, seed and budget; the seeds that ran at both).", "",
           "| house | method | seeds | " + " | ".join(name.get(lr, f"{lr:g}") for lr in rates)
           + " |", "|---" * (len(rates) + 3) + "|"]
    order = _preset_order({p for p, _ in both})
    for (p, m) in sorted(both, key=lambda k: (order.index(k[0]), k[1])):
        vals = [_fmt(_mean(both[(p, m)].get(lr, [])), 3) for lr in rates]
        out.append(f"| {p} | {m} | {', '.join(map(str, sorted(seeds[(p, m)])))} | "
                   + " | ".join(vals) + " |")
    out.append("")
    return out


def navigate_table(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    by, methods = _grouped(rows, NAV_ORDER)
    presets = _preset_order({k[0] for k in by})
    out = ["## Navigation: success / SPL / DTS (m)", "",
           "Each cell: the house's shipped episode set "
           "(`navigation/episodes/<house>.json`, seed 1, "
           "never used for tuning), success = geodesic distance < 1 m at the end; 95 % "
           "Wilson interval of success in brackets for one seed. The baselines end an episode "
           "on arrival (an oracle stop DGMem does not get): `random` (uniform actions, no "
           "training) shows what that stop alone is worth. `bc` is trained on its 500 "
           "demonstrations, the others on the cell's env-step budget.", "",
           "| house | budget | " + " | ".join(methods) + " |",
           "|---" * (len(methods) + 2) + "|"]
    for p in presets:
        cells, budget = [], set()
        for m in methods:
            rs = by.get((p, m), [])
            if not rs:
                cells.append("–")
                continue
            budget |= {r["steps"] for r in rs}
            s, spl, d = (_mean([r[k] for r in rs]) for k in ("success", "spl", "dts"))
            ci = rs[0].get("success_ci95") if len(rs) == 1 else None
            lo, hi = min(r["success"] for r in rs), max(r["success"] for r in rs)
            cells.append(f"{s:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else
                                       f" ({len(rs)} seeds: {lo:.2f}-{hi:.2f})")
                         + f" / {spl:.2f} / {_fmt(d)}")
        out.append(f"| {p} | {', '.join(map(str, sorted(budget)))} | " + " | ".join(cells) + " |")
    means = []
    for m in methods:
        succ = [_mean([r["success"] for r in by[(p, m)]]) for p in presets if by.get((p, m))]
        spls = [_mean([r["spl"] for r in by[(p, m)]]) for p in presets if by.get((p, m))]
        means.append(f"{_mean(succ):.2f} / {_mean(spls):.2f} ({len(succ)} houses)")
    out.append("| **mean** | | " + " | ".join(means) + " |")
    out.append("| paper (8 Gibson scenes, 1M steps) | | " + " | ".join(
        f"{PAPER_NAV[m][0]:.2f} / {PAPER_NAV[m][1]:.2f} / {PAPER_NAV[m][2]:.2f}"
        if math.isfinite(PAPER_NAV[m][0]) else "–" for m in methods) + " |")
    out.append("")
    return out


def _per_episode(rows: list[dict[str, Any]], key: str) -> dict[int, float]:
    """One house's episodes -> ``key`` averaged over the seeds that ran it (a cell's seeds
    share the house's episode set, so an episode id names the same start and goal)."""
    acc: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        for e in r.get("per_episode") or []:
            acc[int(e["episode"])].append(float(e[key]))
    return {k: _mean(v) for k, v in acc.items()}


def paired_difference(rows: list[dict[str, Any]], method: str, key: str = "success"
                      ) -> tuple[float, float, int, int] | None:
    """DGMem minus ``method`` on the same episodes: (difference, 95 % half-width, houses,
    episodes), or None where no house has both with per-episode results.

    Each house weighs the same, as in the table's mean: the difference is the mean of the
    houses' mean paired differences, its variance the sum of their variances over the
    houses' count squared (a stratified estimate; normal interval). Pairing removes the
    episodes' own difficulty from the comparison, which two independent intervals do not."""
    by, _ = _grouped(rows, NAV_ORDER)
    means, var = [], 0.0
    n_eps = 0
    for p in sorted({k[0] for k in by}):
        a = _per_episode(by.get((p, "dgmem"), []), key)
        b = _per_episode(by.get((p, method), []), key)
        common = sorted(set(a) & set(b))
        if len(common) < 2:
            continue
        d = [a[e] - b[e] for e in common]
        m = sum(d) / len(d)
        means.append(m)
        var += sum((x - m) ** 2 for x in d) / (len(d) - 1) / len(d)
        n_eps += len(d)
    if not means:
        return None
    h = len(means)
    return sum(means) / h, 1.96 * math.sqrt(var) / h, h, n_eps


def paired_table(rows: list[dict[str, Any]]) -> list[str]:
    found = [(m, paired_difference(rows, m, "success"), paired_difference(rows, m, "spl"))
             for m in NAV_ORDER[1:]]
    pairs = [(m, s, p) for m, s, p in found if s is not None and p is not None]
    if not pairs:
        return []
    out = ["### DGMem against each baseline on the same episodes", "",
           "DGMem's success (SPL) minus the baseline's, episode by episode on the episode sets "
           "both ran (each episode's result averaged over the seeds that ran it), houses "
           "weighted equally; 95 % normal interval of the paired difference, over episodes "
           "(it treats each trained policy as given, not the spread between training seeds, "
           "which the table above shows).", "",
           "| baseline | houses | episodes | success difference [95 % CI] | "
           "SPL difference [95 % CI] |", "|---|---|---|---|---|"]
    for m, (ds, hs, h, n), (dp, hp, _, _) in pairs:
        out.append(f"| {m} | {h} | {n} | {ds:+.2f} [{ds - hs:+.2f}, {ds + hs:+.2f}] | "
                   f"{dp:+.2f} [{dp - hp:+.2f}, {dp + hp:+.2f}] |")
    out.append("")
    return out


def noise_table(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    by: dict[tuple[str, str, float], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[(r["preset"], r.get("model", ""), float(r.get("tau", 0.0)))].append(r)
    taus = sorted({k[2] for k in by})
    out = ["## Pose-noise ablation: DGMem success / SPL / DTS (m) against tau", "",
           "`reading`: a Gaussian error on each pose reading (m, rad), not accumulated; "
           "`drift`: motion-proportional error integrated along the path (docs/simulator.md). "
           "tau = 0 is the same run under both models.", "",
           "| house | model | " + " | ".join(f"tau = {t:g}" for t in taus) + " |",
           "|---" * (len(taus) + 2) + "|"]
    for p in _preset_order({k[0] for k in by}):
        for model in sorted({k[1] for k in by if k[0] == p}):
            cells = []
            for t in taus:
                rs = by.get((p, model, t), [])
                if not rs:
                    cells.append("–")
                    continue
                s, spl, d = (_mean([r[k] for r in rs]) for k in ("success", "spl", "dts"))
                cells.append(f"{s:.2f} / {spl:.2f} / {_fmt(d)}")
            out.append(f"| {p} | {model} | " + " | ".join(cells) + " |")
    out.append("| paper (mean of 8 scenes) | ? | " + " | ".join(
        (f"{PAPER_NOISE[t][0] / 100:.3f} / {PAPER_NOISE[t][1] / 100:.3f} / "
         f"{PAPER_NOISE[t][2]:.2f}") if t in PAPER_NOISE else "–" for t in taus) + " |")
    out.append("")
    return out


def _by_house(rows: list[dict[str, Any]], key: str) -> dict[tuple[str, str], float]:
    """Mean of ``key`` over seeds, per (house, method)."""
    acc: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in rows:
        acc[(r["preset"], r["method"])].append(r[key])
    return {k: _mean(v) for k, v in acc.items()}


def _names(rows: list[tuple[str, float]]) -> str:
    return ", ".join(f"{m} {v:.3f}" for m, v in rows)


def targets(explore: list[dict[str, Any]], navigate: list[dict[str, Any]],
            noise: list[dict[str, Any]]) -> list[str]:
    """The paper-comparison targets (docs/experiments.md), checked against the rows present
    (what is missing says so)."""
    out = ["## Targets, checked against the rows present", ""]
    cov = _by_house(explore, "coverage")
    houses = [p for p in LARGEST if (p, "dgmem") in cov]
    for p in houses:
        rivals = {m: v for (h, m), v in cov.items() if h == p and m != "dgmem"}
        d = cov[(p, "dgmem")]
        behind = sorted((m, v) for m, v in rivals.items() if v >= d)
        past = sorted((m, v) for m, v in rivals.items() if v < d)
        verdict = (f"ahead of {_names(past)}" if not behind else
                   f"NOT ahead: behind {_names(behind)}"
                   + (f"; ahead of {_names(past)}" if past else ""))
        out.append(f"- exploration, {p}: DGMem {d:.3f} {verdict}"
                   + ("" if len(rivals) == 4 else f" ({4 - len(rivals)} baselines missing)"))
    if len(houses) < len(LARGEST):
        out.append(f"- exploration: {len(LARGEST) - len(houses)} of the five largest houses "
                   f"({', '.join(p for p in LARGEST if p not in houses)}) not run yet")
    succ, spl = _by_house(navigate, "success"), _by_house(navigate, "spl")
    nav_houses = _preset_order({h for h, m in succ if m == "dgmem"})
    for p in nav_houses:
        beaten = [m for m in ("bc", "ppo_dense", "ppo_sparse") if (p, m) in succ]
        lost = [m for m in beaten if succ[(p, m)] >= succ[(p, "dgmem")]]
        out.append(f"- navigation, {p}: DGMem success {succ[(p, 'dgmem')]:.2f} "
                   + (f"ahead of {', '.join(beaten)}" if beaten and not lost else
                      f"not ahead of {', '.join(lost)}" if lost else "(no baseline yet)")
                   + (f"; dagger {succ[(p, 'dagger')]:.2f}" if (p, "dagger") in succ else ""))
    if nav_houses:
        m_s = _mean([succ[(p, "dgmem")] for p in nav_houses])
        m_spl = _mean([spl[(p, "dgmem")] for p in nav_houses])
        out.append(f"- navigation mean over {len(nav_houses)} of 8 houses: success {m_s:.2f} "
                   f"(target >= 0.60), SPL {m_spl:.2f} (target >= 0.45)")
        both = [p for p in nav_houses if (p, "dagger") in succ]
        if both:
            d_s = _mean([succ[(p, "dgmem")] for p in both])
            g_s = _mean([succ[(p, "dagger")] for p in both])
            verdict = "met" if d_s >= g_s - 0.05 else "NOT met"
            out.append(f"- navigation against dagger, mean over the houses it ran "
                       f"({', '.join(both)}): DGMem {d_s:.2f}, dagger {g_s:.2f} (target: "
                       f"ahead or within 0.05: {verdict})")
    by = {(r["preset"], r.get("model", ""), float(r.get("tau", 0.0))): r["success"]
          for r in noise}
    for p in _preset_order({k[0] for k in by}):
        zero = next((v for (h, _, t), v in by.items() if h == p and t == 0.0), None)
        for model in ("reading", "drift"):
            top = by.get((p, model, 0.3))
            if zero is not None and top is not None:
                out.append(f"- noise, {p}, {model}: tau 0.3 costs {100 * (zero - top):.0f} "
                           f"points of success against tau 0"
                           + (" (target <= 5)" if model == "reading" else " (reported)"))
    out.append("")
    return out if len(out) > 3 else []


def with_noise_free(noise: list[dict[str, Any]], navigate: list[dict[str, Any]]
                    ) -> list[dict[str, Any]]:
    """The tau = 0 column: a noise-free DGMem run is the same run under every model, and it
    is the navigation table's DGMem cell when house, seed and budget agree (the runner trains
    it once, ``runs/dgmem/<key>``), so that row stands in where no tau = 0 noise row exists."""
    out = list(noise)
    have = {(r["preset"], r["seed"], r["steps"], r.get("model", ""))
            for r in noise if float(r.get("tau", 0.0)) == 0.0}
    models: dict[tuple[str, int, int], set[str]] = {
        (r["preset"], r["seed"], r["steps"]): set() for r in noise}
    for r in noise:
        models[(r["preset"], r["seed"], r["steps"])].add(r.get("model", ""))
    for r in navigate:
        key = (r["preset"], r["seed"], r["steps"])
        if r["method"] != "dgmem" or key not in models:
            continue
        for m in models[key]:
            if (*key, m) not in have:
                out.append({**r, "model": m, "tau": 0.0, "from": "navigate"})
    return out


def _noise_curves(noise: list[dict[str, Any]]
                  ) -> dict[tuple[str, str], list[tuple[float, float]]]:
    """Mean success at each tau, per (house, model), in tau order: the noise plot's lines."""
    by: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    for r in noise:
        by[(r["preset"], r.get("model", ""), float(r.get("tau", 0.0)))].append(r["success"])
    out: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for p in _preset_order({k[0] for k in by}):
        for model in sorted({k[1] for k in by if k[0] == p}):
            out[(p, model)] = sorted((t, _mean(v)) for (q, m, t), v in by.items()
                                     if q == p and m == model)
    return out


def _plots(results: Path, explore: list[dict[str, Any]], navigate: list[dict[str, Any]],
           noise: list[dict[str, Any]] | None = None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir = Path(results) / "plots"
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = []
    presets = _preset_order({r["preset"] for r in explore})
    if presets:
        cols = min(4, len(presets))
        rows_n = math.ceil(len(presets) / cols)
        fig, axes = plt.subplots(rows_n, cols, figsize=(4 * cols, 3.2 * rows_n), squeeze=False)
        for ax, p in zip(axes.flat, presets):
            for m in EXPLORE_ORDER:
                for r in (r for r in explore if r["preset"] == p and r["method"] == m):
                    xs, ys = zip(*r["curve"])
                    ax.plot(xs, ys, label=f"{m} s{r['seed']}", lw=1.6 if m == "dgmem" else 1)
            ax.set_title(p)
            ax.set_xlabel("env steps")
            ax.set_ylabel("coverage")
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in list(axes.flat)[len(presets):]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(out_dir / "coverage.png", dpi=110)
        plt.close(fig)
        lines.append("![coverage curves](plots/coverage.png)")
    presets = _preset_order({r["preset"] for r in navigate})
    if presets:
        methods = [m for m in NAV_ORDER if any(r["method"] == m for r in navigate)]
        fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(presets) + 2) * 2, 3.4))
        width = 0.8 / max(1, len(methods))
        for ax, key in zip(axes, ("success", "spl")):
            for k, m in enumerate(methods):
                vals = [_mean([r[key] for r in navigate if r["preset"] == p and
                               r["method"] == m]) for p in presets]
                ax.bar([i + k * width for i in range(len(presets))],
                       [0 if not math.isfinite(v) else v for v in vals], width, label=m)
            ax.set_xticks([i + width * (len(methods) - 1) / 2 for i in range(len(presets))],
                          presets)
            ax.set_ylim(0, 1)
            ax.set_ylabel(key)
            ax.grid(axis="y", alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "navigate.png", dpi=110)
        plt.close(fig)
        lines.append("![success and SPL](plots/navigate.png)")
    curves = _noise_curves(noise or [])
    if curves:
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for (p, model), pts in curves.items():
            ts, ss = zip(*pts)
            ax.plot(ts, ss, marker="o", ls="-" if model == "reading" else "--",
                    label=f"{p} ({model})")
        # the paper's means over its 8 scenes: tau = 0 is its Table II DGMem row, the rest
        # its noise ablation
        pt = [0.0, *sorted(PAPER_NOISE)]
        ax.plot(pt, [PAPER_NAV["dgmem"][0]] + [PAPER_NOISE[t][0] / 100 for t in pt[1:]],
                color="k", marker="s", lw=2, label="paper (mean of 8 scenes)")
        ax.set_xlabel("pose noise tau (m, rad)")
        ax.set_ylabel("success")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "noise.png", dpi=110)
        plt.close(fig)
        lines.append("![success against pose noise](plots/noise.png)")
    return lines


def _range_success(row: dict[str, Any]) -> dict[str, float]:
    """A navigation row's success per distance bin of its episode set: the row's own
    ``by_range`` (DGMem's evaluation writes it), else from ``per_episode`` and the house's
    shipped episode set (the baselines' rows index its episodes in order)."""
    if row.get("by_range"):
        return {k: float(v["success"]) for k, v in row["by_range"].items()}
    per = row.get("per_episode")
    if not per:
        return {}
    from dgmem.navigation.episodes import EPISODE_DIR
    path = EPISODE_DIR / f"{row['preset']}.json"
    if not path.exists():
        return {}
    eps = json.loads(path.read_text())["episodes"]
    hits: dict[str, list[float]] = defaultdict(list)
    for e in per:
        i = int(e["episode"])
        if 0 <= i < len(eps) and "range" in eps[i]:
            hits[eps[i]["range"]].append(float(bool(e["success"])))
    return {k: _mean(v) for k, v in sorted(hits.items(), key=lambda kv: float(
        kv[0].split("-")[0]))}


def range_table(rows: list[dict[str, Any]]) -> list[str]:
    """Success by start-goal distance: the sanity check of the baselines (a policy that
    learned anything beats the random reference where goals are near)."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[(r["preset"], r["method"])].append(r)
    if not by:
        return []
    methods = [m for m in NAV_ORDER if any(k[1] == m for k in by)]
    out = ["### Navigation success by start-goal distance", "",
           "Geodesic distance bins of the episode set; the baselines' sanity check is the "
           "nearest bin, where the random reference's oracle stop already succeeds often.", "",
           "| house | distance | " + " | ".join(methods) + " |",
           "|---" * (len(methods) + 2) + "|"]
    for p in _preset_order({k[0] for k in by}):
        ranges = {m: [_range_success(r) for r in by.get((p, m), [])] for m in methods}
        bins = sorted({b for rs in ranges.values() for d in rs for b in d},
                      key=lambda b: float(b.split("-")[0]))
        for b in bins:
            cells = []
            for m in methods:
                vals = [d[b] for d in ranges[m] if b in d]
                cells.append(f"{_mean(vals):.2f}" if vals else "–")
            out.append(f"| {p} | {b} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def _ppo_lr(r: dict[str, Any]) -> float:
    """The row's ``experiment.ppo_lr`` (0: the learner's schedule, as before it existed)."""
    return float(r.get("ppo_lr", 0.0))


def _other_lr(r: dict[str, Any]) -> bool:
    """A PPO row at a learning rate other than the shipped default's: not a table cell."""
    return r["method"] in PPO_METHODS and _ppo_lr(r) != default_ppo_lr()


def sanity_table(sanity: list[dict[str, Any]], navigate: list[dict[str, Any]]) -> list[str]:
    """Baselines trained on their own start-goal ranges (``experiment.train_distance_bins``,
    cells named ``__pairs...``), ``ppo_point`` (PPO told where the goal is) and PPO rows at
    another learning rate: does the learner learn at all where the task is easy? Beside each:
    its training success and steps per episode over its first and last 100 episodes (with the
    mean shortest path: the oracle stop makes success alone flatter than it is), and its and
    the random reference's success in the episode set's nearest bin."""
    if not sanity:
        return []
    out = ["### Sanity checks: baselines on easier tasks", "",
           "Trained on start-goal pairs of the ranges shown (`experiment.train_distance_bins`) "
           "instead of the episode set's; scored on the same episode set as the table above. "
           "`ppo_point` is dense PPO told the goal's distance and bearing at every step "
           "(PointGoal) instead of shown its image: it checks PPO, the reward and the network "
           "apart from recognising a goal.",
           "", "| house | method | learning rate | budget | training pairs (m) | training "
           "success, first → "
           "last 100 episodes | steps per training episode, first → last 100 (shortest path, in "
           "moves) | episode-set success (nearest bin) | random (nearest bin) |",
           "|---|---|---|---|---|---|---|---|---|"]
    rand = {r["preset"]: _range_success(r) for r in navigate if r["method"] == "random"}
    for r in sorted(sanity, key=lambda r: (r["preset"], r["method"], _ppo_lr(r), r["steps"])):
        near = _range_success(r)
        b = min(near, key=lambda k: float(k.split("-")[0])) if near else None
        rr = rand.get(r["preset"], {})
        t = r.get("train", {})
        first, last = t.get("train_success_first100"), t.get("train_success_last100")
        learned = (f"{first:.2f} → {last:.2f}" if first is not None and last is not None
                   else "–")
        s1, s2 = t.get("train_steps_first100"), t.get("train_steps_last100")
        length = (f"{s1:.0f} → {s2:.0f} ({t.get('train_shortest_moves_mean', 0):.1f})"
                  if s1 is not None and s2 is not None else "–")
        scored = f"{r['success']:.2f}" + (f" ({b}: {near[b]:.2f})" if b else "")
        ref = f"{rr[b]:.2f}" if b and b in rr else "–"
        bins = ", ".join(f"{x:g}" for x in r.get("train_distance_bins") or []) or \
            "the episode set's"
        lr = ("–" if r["method"] not in PPO_METHODS else
              f"{_ppo_lr(r):g}" if _ppo_lr(r) > 0 else "the learner's (the paper's)")
        out.append(f"| {r['preset']} | {r['method']} | {lr} | {r['steps']} | {bins} | "
                   f"{learned} | {length} | {scored} | {ref} |")
    out.append("")
    return out


def render(results: Path, experiment: str | None = None) -> Path:
    """Write ``<results>/results.md`` (all three tables) and the plots; returns the path."""
    results = Path(results)
    explore, navigate, noise = (load_rows(results, e) for e in ("explore", "navigate", "noise"))
    explore_all = explore
    explore, old = explore_main(explore_all)
    sanity = [r for r in navigate if r.get("train_distance_bins") or r["method"] in SANITY_ONLY
              or _other_lr(r)]
    navigate = [r for r in navigate if r not in sanity]
    noise = with_noise_free(noise, navigate)
    text = ["# The paper's experiments on dgmem's houses", "",
            "Generated by `dgmem experiment` from the cell rows under this directory "
            "(`<experiment>/cells/*.json`); commands, budgets and wall times: "
            "docs/experiments.md.", ""]
    for part in (explore_table(explore, old), along_table(explore, old),
                 curiosity_rate_table(explore_all),
                 navigate_table(navigate), paired_table(navigate), range_table(navigate),
                 sanity_table(sanity, navigate), noise_table(noise),
                 targets(explore, navigate, noise)):
        text += part
    try:
        text += _plots(results, explore, navigate, noise)
    except (ImportError, OSError) as exc:      # the tables matter more than the figures
        text.append(f"(plots not drawn: {exc})")
    path = results / "results.md"
    results.mkdir(parents=True, exist_ok=True)
    atomic_write(path, ("\n".join(text) + "\n").encode())
    return path
