"""The peer bench's summary: medians of the rounds per (side, K), each side's best K."""

from __future__ import annotations

from dgmem.tools.bench.peer import FRAMES, LAG, Measure, summarize


def _m(side: str, k: int, rate: float, cpu: float) -> Measure:
    return Measure(side, k, rate, cpu, 30.0, int(30 * rate))


def test_medians_best_k_and_the_ratio_of_the_bests():
    rows = [_m("sample_factory", 4, r, 2.0) for r in (900.0, 950.0, 1000.0)] + \
           [_m("sample_factory", 8, r, 2.2) for r in (800.0, 1200.0, 850.0)] + \
           [_m("dgmem", 4, r, c) for r, c in ((700.0, 2.6), (760.0, 2.5), (720.0, 2.7))]
    s = summarize(rows)
    assert s["medians"]["sample_factory"]["4"]["steps_per_s"] == 950.0   # type: ignore[index]
    assert s["best_envs"] == {"sample_factory": 4, "dgmem": 4}     # a median, not a best run
    assert s["ratio_steps_per_s"] == round(720.0 / 950.0, 3)
    assert s["ratio_cpu_ms_per_step"] == round(2.6 / 2.0, 3)


def test_sample_factory_progress_lines_are_read():
    line = ("[2026-12-24 20:00:05,000][01234] Fps is (10 sec: 939.2, 60 sec: 920.0, 300 sec: "
            "nan). Total num frames: 123456. Throughput: 0: 939.2. Samples: 123456. Policy #0 "
            "lag: (min: 0.0, avg: 1.5, max: 4.0)")
    assert FRAMES.search(line).group(1) == "123456"              # type: ignore[union-attr]
    assert LAG.search(line).groups() == ("1.5", "4.0")            # type: ignore[union-attr]
