"""An interrupted `fit --by-subject` resumes: subjects already fitted are not fitted again."""

import json

import pytest

import bayes_modirl.workflow.fit as fit_module
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import PARTIAL, fit
from bayes_modirl.workflow.simulate import simulate_study


@pytest.fixture(scope="module")
def steps(qtables):
    st = simulate_study([0.5, 0.3, 0.2], 30.0, n_subjects=3, n_trials=1, n_steps=150, seed=8,
                        qtables=qtables)  # fmt: skip
    return st.steps


class Interrupted(Exception):
    """Stands for the user's Ctrl-C in the middle of a run."""


def _fits(result):
    return [{k: v for k, v in f.items() if k != "seconds"} for f in result.to_json()["fits"]]


def _counting(monkeypatch, stop_at=None):
    calls = []
    real = fit_module._fit_subject
    stop = [stop_at]

    def counted(*args, **kwargs):
        calls.append(args[4])  # the subject's seed
        if stop[0] is not None and len(calls) == stop[0]:
            stop[0] = None  # interrupted once
            raise Interrupted
        return real(*args, **kwargs)

    monkeypatch.setattr(fit_module, "_fit_subject", counted)
    return calls


def test_an_interrupted_fit_resumes_where_it_stopped(steps, qtables, tmp_path, monkeypatch):
    settings = dict(method="mle", eta=30.0, by_subject=True, qtables=qtables, seed=4)
    whole = fit(steps, **settings)
    calls = _counting(monkeypatch, stop_at=3)
    with pytest.raises(Interrupted):
        fit(steps, checkpoint=tmp_path, **settings)
    assert len(list((tmp_path / PARTIAL).glob("*.nc"))) == 2  # two subjects were finished
    calls.clear()
    resumed = fit(steps, checkpoint=tmp_path, **settings)
    assert calls == [4 + 2]  # only the third subject (seed + 2) is fitted again
    assert _fits(resumed) == _fits(whole)
    calls.clear()
    other = fit(steps, checkpoint=tmp_path, **{**settings, "eta": 20.0})  # other settings
    assert len(calls) == 3 and _fits(other) != _fits(whole)


def test_the_command_line_checkpoints_into_out_and_cleans_up(steps, tmp_path, capsys):
    steps.to_csv(tmp_path / "steps.csv", index=False)
    argv = ["fit", str(tmp_path / "steps.csv"), "--method", "mle", "--eta", "30",
            "--by-subject", "--json", "--out", str(tmp_path / "fit")]  # fmt: skip
    assert main(argv) == 0
    assert len(json.loads(capsys.readouterr().out)["fits"]) == 3
    assert not (tmp_path / "fit" / PARTIAL).exists()
    assert sorted(p.name for p in (tmp_path / "fit").glob("fit_*.nc")) == [
        "fit_S01.nc", "fit_S02.nc", "fit_S03.nc"]  # fmt: skip


def test_a_torn_checkpoint_is_fitted_again(steps, qtables, tmp_path, monkeypatch):
    settings = dict(method="mle", eta=30.0, by_subject=True, qtables=qtables, seed=4)
    fit(steps, checkpoint=tmp_path, **settings)
    first = sorted((tmp_path / PARTIAL).glob("*.nc"))[0]
    first.write_bytes(b"not a netcdf file")
    calls = _counting(monkeypatch)
    again = fit(steps, checkpoint=tmp_path, **settings)
    assert len(calls) == 1 and _fits(again) == _fits(fit(steps, **settings))
