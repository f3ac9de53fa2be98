"""Units of work on a Dask cluster: a local cluster of two worker processes gives the numbers
of a run in this process (calibration ranks, per-subject fits of the example study, a sweep's
batches), also when a worker is killed in the middle of a run; without Dask, --workers fails
with one line naming the extra."""

import json
import signal
import sys
import warnings

import cloudpickle
import numpy as np
import pandas as pd
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow import calibrate as cal
from bayes_modirl.workflow import cluster
from bayes_modirl.workflow.cli import main

distributed = pytest.importorskip("distributed")
cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the plugin below, on workers

# Gridwalk on a small problem: seconds in this process
TINY = cal.CalibrationSettings(
    simulations=12,
    hierarchical_simulations=2,
    n_kept=9,
    bins=5,
    n_steps=20,
    n_subjects=2,
    subject_steps=10,
    gridwalk_warmup=50,
    gridwalk_max_thin=20,
)
FIT = {"method": "nuts", "eta": 30.0, "draws": 20, "warmup": 20, "chains": 1}


@pytest.fixture(scope="module")
def client():
    with cluster.open_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def example_steps():
    steps, _ = bm.encode_files(bm.EXAMPLE_DIR / "trajectories.csv", bm.EXAMPLE_DIR / "layout.csv")
    return steps


def _calibrate(out, qtables, client=None):
    return cal.calibrate(
        out, settings=TINY, samplers=["gridwalk"], qtables=qtables, progress=False, client=client
    )


def _ranks(out):
    return cal.read_ranks(out, "gridwalk").drop(columns="seconds")


@pytest.fixture(scope="module")
def serial_ranks(tmp_path_factory, qtables):
    out = tmp_path_factory.mktemp("serial")
    _calibrate(out, qtables)
    return _ranks(out)


def _fits(study):
    return [(f.subject, f.summary, f.datatree["posterior"].dataset["w"].values) for f in study.fits]


def test_fit_by_subject_on_two_workers_matches_serial(client, example_steps):
    with warnings.catch_warnings(record=True) as here:
        warnings.simplefilter("always")
        serial = bm.fit(example_steps, by_subject=True, progress=False, **FIT)
    with warnings.catch_warnings(record=True) as there:
        warnings.simplefilter("always")
        parallel = bm.fit(example_steps, by_subject=True, progress=False, client=client, **FIT)
    assert len(serial.fits) == example_steps["subject"].nunique() > 2
    for (s1, summary1, w1), (s2, summary2, w2) in zip(_fits(serial), _fits(parallel), strict=True):
        assert s1 == s2 and summary1 == summary2
        np.testing.assert_array_equal(w1, w2)
    # the workers' warnings (too few draws for these short chains) reach this process
    assert sorted(str(w.message) for w in here) == sorted(str(w.message) for w in there)
    assert here
    # both workers took part
    assert len({f.seconds for f in parallel.fits}) > 1


def test_calibrate_on_two_workers_matches_serial(client, serial_ranks, tmp_path, qtables):
    report = _calibrate(tmp_path, qtables, client)
    pd.testing.assert_frame_equal(_ranks(tmp_path), serial_ranks)
    assert report["samplers"]["gridwalk"]["n_simulations"] == TINY.simulations
    # a second run finds every simulation done and changes nothing
    before = (tmp_path / "gridwalk_ranks.csv").read_bytes()
    _calibrate(tmp_path, qtables, client)
    assert (tmp_path / "gridwalk_ranks.csv").read_bytes() == before


def test_map_units_delivers_each_unit_once_in_key_order(client):
    seen = []
    out = cluster.map_units(
        pow,
        {k: (k,) for k in (3, 1, 2)},
        shared=(2,),
        client=client,
        on_result=lambda k, v: seen.append(k),
        progress=False,
    )
    assert list(out.items()) == [(3, 8), (1, 2), (2, 4)]
    assert sorted(seen) == [1, 2, 3]


def test_a_failing_unit_raises_here(client):
    with pytest.raises(ZeroDivisionError):
        cluster.map_units(divmod, {0: (1, 0)}, client=client, retries=0, progress=False)


class KillOnce(distributed.WorkerPlugin):
    """Kill the worker process (SIGKILL) shortly after it starts its first unit, once."""

    def __init__(self, marker):
        self.marker = str(marker)

    def setup(self, worker):
        self.worker = worker

    def transition(self, key, start, finish, **kwargs):
        import os
        import threading
        from pathlib import Path

        if finish == "executing" and not Path(self.marker).exists():
            Path(self.marker).touch()
            threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGKILL)).start()


def test_a_worker_killed_mid_run_loses_nothing(client, serial_ranks, tmp_path, qtables):
    pids = set(cluster.worker_pids(client).values())
    marker = tmp_path / "killed"
    client.register_plugin(KillOnce(marker), name="kill-once")
    try:
        report = _calibrate(tmp_path / "out", qtables, client)
    finally:
        client.unregister_worker_plugin("kill-once")
    assert marker.exists()
    assert len(pids - set(cluster.worker_pids(client).values())) == 1  # one was replaced
    ranks = _ranks(tmp_path / "out")
    assert list(ranks["simulation"]) == list(range(TINY.simulations))  # none lost, none twice
    pd.testing.assert_frame_equal(ranks, serial_ranks)
    assert report["samplers"]["gridwalk"]["n_simulations"] == TINY.simulations


def test_without_dask_the_error_names_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` fails
    with pytest.raises(InputError, match=r"bayes_modirl\[cluster\]"):
        with cluster.open_client(workers=2):
            pass
    argv = ["calibrate", "--quick", "--out", str(tmp_path), "--workers", "2"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'bayes_modirl[cluster]'" in err
    assert not list(tmp_path.iterdir())  # refused before anything was written
    # no flag: the work runs in this process, Dask or not
    with cluster.open_client() as none:
        assert none is None


def test_cluster_options_are_checked(capsys, example_steps):
    steps = str(bm.EXAMPLE_DIR / "trajectories.csv")
    assert main(["fit", steps, "--workers", "2"]) == 2
    assert "--by-subject" in capsys.readouterr().err
    with pytest.raises(InputError, match="one of --workers and --scheduler"):
        with cluster.open_client(workers=2, scheduler="tcp://127.0.0.1:1"):
            pass
    assert main(["fit", steps, "--by-subject", "--workers", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
    with pytest.raises(InputError, match="by_subject"):
        bm.fit(example_steps, method="mle", eta=30.0, client=object())


def test_sweep_chunks_on_two_workers_match_one_batch(client, qtables):
    from bayes_modirl.workflow import experiments as ex

    rng = np.random.default_rng(5)
    n_data = 1030  # two chunks of the batched MLE, the second one padded
    states = rng.integers(0, 121, size=(n_data, 12, 3))
    actions = rng.integers(0, 5, size=(n_data, 12))
    units = ex.batch_units("mle", n_data)
    assert [len(u) for u in units] == [1024, 1024] and units[1][-1] == n_data - 1
    run = ex.Run(None, True, 0, qtables, False)
    serial = ex.estimate_many(run, states, actions, ["mle"], seed=3)
    parallel = ex.estimate_many(
        ex.Run(None, True, 0, qtables, False, client), states, actions, ["mle"], seed=3
    )
    for m in ("mle",):
        a, b = serial[m], parallel[m]
        assert a.method == b.method
        for name in ("w", "eta", "converged", "w_sd"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.details.keys() == b.details.keys()
        for d in a.details:
            np.testing.assert_array_equal(a.details[d], b.details[d])


def test_by_subject_checkpoints_arrive_from_the_workers(client, example_steps, tmp_path):
    """With a cluster, each subject's fit is checkpointed as it arrives; a rerun fits none."""
    from bayes_modirl.workflow.fit import PARTIAL

    settings = dict(by_subject=True, progress=False, method="mle", eta=30.0)
    first = bm.fit(example_steps, client=client, checkpoint=tmp_path, **settings)
    n = example_steps["subject"].nunique()
    assert len(list((tmp_path / PARTIAL).glob("*.nc"))) == n
    again = bm.fit(example_steps, client=None, checkpoint=tmp_path, **settings)
    assert [f.seconds for f in again.fits] == [f.seconds for f in first.fits]  # not refitted
    assert [f.summary for f in again.fits] == json.loads(
        json.dumps([f.summary for f in first.fits])
    )
