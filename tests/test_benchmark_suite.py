"""The benchmark suite (benchmarks/) at tiny sizes, so that ``make bench`` cannot rot.

Speed is not asserted here (figures come from ``make bench``); these tests check that every
piece runs, that the JSON file has the machine and the rows, and that the NumPy reference
Gridwalk samples the exact grid posterior (a wrong reference would make the speed-up
meaningless).
"""

from __future__ import annotations

import dataclasses
import json
import sys

import jax
import numpy as np
import pytest

import bayes_modirl.inference as bi
from benchmarks import bench_single, config, data, fit_worker, run
from benchmarks.bench_nuts import run_worker
from benchmarks.measure import CompileCounter, run_process
from benchmarks.numpy_gridwalk import grid_weights, gridwalk
from benchmarks.posterior import agreement, summarize_draws
from benchmarks.report import Result

TINY = dataclasses.replace(
    config.QUICK,
    chains=1,
    draws=20,
    warmup=20,
    nuts_steps=30,
    single_steps=(30,),
    warm_repeats=1,
    many_subjects=3,
    many_steps=(20, 30),
    many_draws=10,
    gw_steps=(30,),
    gw_chains=(2,),
    gw_draws=200,
    gw_warmup=20,
    gw_reference_steps=300,
    precision_steps=(30,),
)


def test_reference_gridwalk_samples_the_exact_grid_posterior(qtables):
    F, actions = data.world_data(60, seed=2)
    exact = bi.grid_posterior(F, actions, eta=data.ETA, delta=0.1)
    for proposal in ("neighbour", "uniform"):
        draws = gridwalk(F, actions, data.ETA, delta=0.1, n_steps=6000, proposal=proposal, seed=3)
        summary = summarize_draws(w=draws[None])
        z = [
            abs(summary[f"w[{n}]"]["mean"] - exact.mean[n]) / summary[f"w[{n}]"]["mcse"]
            for n in range(3)
        ]
        assert max(z) < 4, (proposal, z)
        assert np.allclose(draws.sum(axis=1), 1.0)
    # the grid is the package's grid
    assert np.allclose(np.sort(grid_weights(3, 0.1), axis=0), np.sort(exact.grid, axis=0))


def test_agreement_detects_different_posteriors():
    rng = np.random.default_rng(0)
    a = summarize_draws(x=rng.normal(size=(2, 500)))
    b = summarize_draws(x=rng.normal(size=(2, 500)))
    c = summarize_draws(x=rng.normal(0.5, 1.0, size=(2, 500)))
    assert agreement(a, b) < 4
    assert agreement(a, c) > 4


def test_worker_restates_the_package_eta_prior():
    assert (fit_worker.ETA_PRIOR_LOC, fit_worker.ETA_PRIOR_SCALE) == pytest.approx(bi.ETA_PRIOR)


def test_result_goals():
    assert Result("g", "c", 4.0, "x", ">= 3").met is True
    assert Result("g", "c", 2.0, "x", ">= 3").met is False
    assert Result("g", "c", 1.5, "s", "<= 1").met is False
    assert Result("g", "c", None, "s", "<= 1").met is None
    assert Result("g", "c", 1.0, "").met is None


def test_compile_counter_counts_each_compilation():
    f = jax.jit(lambda x: x * 3.0 + 1.0)
    with CompileCounter() as first:
        f(np.ones(7, np.float32))
    with CompileCounter() as again:
        f(np.ones(7, np.float32) * 2)
    with CompileCounter() as new_shape:
        f(np.ones(8, np.float32))
    assert first.total == 1 and again.total == 0 and new_shape.total == 1


def test_run_process_measures_the_childs_own_peak_memory():
    code = "import numpy as np, time; x = np.ones({} * 2**20 // 8); time.sleep(0.2); print(x.sum())"
    small = run_process([sys.executable, "-c", code.format(1)])
    big = run_process([sys.executable, "-c", code.format(300)])
    assert 300 < big.max_rss_mib < small.max_rss_mib + 330
    assert small.max_rss_mib < 200  # not this (large) process's memory before exec
    assert big.wall > 0.2 and "39321600" in big.output
    spawn = "import subprocess, sys; subprocess.run([sys.executable, '-c', {!r}], check=True)"
    tree = run_process([sys.executable, "-c", spawn.format(code.format(300))])
    assert tree.max_rss_mib < 200 < 300 < tree.tree_rss_mib
    with pytest.raises(RuntimeError, match="exited with 3"):
        run_process([sys.executable, "-c", "import sys; sys.exit(3)"])


def test_run_writes_table_and_json(tmp_path, monkeypatch, capsys, qtables):
    monkeypatch.setattr(run, "QUICK", TINY)
    out = tmp_path / "bench.json"
    assert run.main(["--quick", "--only", "gridwalk", "--no-pymc", "--out", str(out)]) == 0
    payload = json.loads(out.read_text())
    machine = payload["runs"][0]["machine"]
    assert machine["cores"] >= 1 and machine["jax_devices"] and machine["versions"]["jax"]
    groups = {r["group"] for r in payload["results"]}
    assert groups == {"gridwalk"}
    assert all(r["value"] is not None for r in payload["results"])
    assert "speed-up" in capsys.readouterr().out
    # --merge keeps the rows of benchmarks not run again
    payload["results"].append({**payload["results"][0], "group": "other"})
    payload["runs"][0]["benchmarks"].append("other")
    out.write_text(json.dumps(payload))
    assert (
        run.main(["--quick", "--only", "gridwalk", "--no-pymc", "--out", str(out), "--merge"]) == 0
    )
    merged = json.loads(out.read_text())
    assert [r["group"] for r in merged["results"]].count("other") == 1
    assert len(merged["runs"]) == 2
    capsys.readouterr()
    assert run.main(["--markdown", str(out)]) == 0
    assert "| case | value |" in capsys.readouterr().out
    assert {r["run"] for r in merged["results"] if r["group"] == "gridwalk"} == {1}
    with pytest.raises(SystemExit):
        run.main(["--only", "nonsense"])


def test_cold_worker_process(tmp_path, qtables):
    F, actions = data.world_data(30, seed=0)
    path = tmp_path / "d.npz"
    np.savez(path, F=F[None], actions=actions[None])
    ctx = config.Context(sizes=TINY, workdir=tmp_path)
    r = run_worker(ctx, sys.executable, "package", path, "tiny", fits=2, extra=("--groups",))
    assert len(r["fit_seconds"]) == 2 and r["process_wall"] > sum(r["fit_seconds"])
    assert r["import_seconds"] > 0 and r["max_rss_mib"] > 50
    assert set(r["posterior"][0]) == {"w[0]", "w[1]", "w[2]", "eta"}


def test_gradient_timing_and_many_subjects(tmp_path, qtables):
    F, actions = data.world_data(30, seed=0)
    assert 0 < bench_single.gradient_seconds(F, actions, n=50) < 1
    ctx = config.Context(sizes=TINY, workdir=tmp_path)
    rows, detail = bench_single._many(ctx)
    by_case = {r.case.split(": ")[1]: r for r in rows}
    assert by_case["compilations of the sampler program"].met is True
    assert (
        sum(detail["compilations_by_function"].values()) == by_case["XLA compilations, total"].value
    )


@pytest.mark.slow
def test_quick_benchmark_runs_whole(tmp_path):
    out = tmp_path / "quick.json"
    proc = run_process([sys.executable, "benchmarks/run.py", "--quick", "--out", str(out)])
    payload = json.loads(out.read_text())
    assert "FAILED" not in {r["case"] for r in payload["results"]}, proc.output[-2000:]
