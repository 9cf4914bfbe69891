"""``dgmem bench encoder`` and ``dgmem bench memory`` as a user runs them (tiny budgets)."""

from __future__ import annotations

import json

import pytest

from dgmem.cli import main


def _last_json(capsys) -> dict:
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


def test_bench_memory_reports_obs_per_s_beside_brute_force(capsys):
    assert main(["bench", "memory", "--sizes", "300,3000", "--observations", "400",
                 "--json"]) == 0
    r = _last_json(capsys)
    assert set(r["obs_per_s"]) == set(r["bruteforce_nn_per_s"]) == {"300", "3000"}
    for s in r["by_size"].values():
        assert s["obs_per_s"] > 0 and s["bruteforce_nn_per_s"] > 0 and s["admitted"] > 0
        assert s["obs_per_s_sqlite"] > 0 and s["localized"] == 4
        assert s["obs_per_s_batched"] > 0 and s["batch"] == 4


def test_bench_encoder_reports_each_candidate(capsys):
    assert main(["bench", "encoder", "--presets", "studio", "--db", "30", "--queries", "10",
                 "--encoders", "tiny,gradpyr", "--json"]) == 0
    r = _last_json(capsys)
    assert set(r["candidates"]) == {"tiny", "gradpyr"} and r["winner"] in r["candidates"]


@pytest.mark.parametrize("argv, msg", [
    (["bench", "memory", "--sizes", "ten"], "--sizes expects"),
    (["bench", "memory", "--sizes", "5"], "node counts >= 10"),
    (["bench", "memory", "--observations", "3"], "--observations must be"),
    (["bench", "encoder", "--encoders", "vgg"], "unknown encoder 'vgg'"),
    (["bench", "encoder", "--presets", "castle"], "unknown preset 'castle'"),
    (["bench", "encoder", "--db", "2"], "--db and --queries"),
    (["bench", "stack", "--envs-per-actor", "0"], "--envs-per-actor must be in [1, 64]"),
    (["bench", "stack", "--envs-per-actor", "1,x"], "--envs-per-actor must be comma-separated"),
    (["bench", "stack", "--actors", "0"], "--actors must be in [1, 16]"),
    (["bench", "transport", "--envs", "65"], "--envs must be in [1, 64]"),
    (["bench", "cost", "--rounds", "0"], "--rounds >= 1"),
    (["bench", "cost", "--envs-per-actor", "0"], "--envs-per-actor must be in [1, 64]"),
])
def test_bad_bench_arguments_are_one_line_errors_with_exit_2(capsys, argv, msg):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1
