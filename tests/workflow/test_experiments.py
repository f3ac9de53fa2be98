"""The paper's figures reproduce at quick size: files, and numbers that mean something."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.experiments import FIGURES, perturb_states, reproduce


@pytest.fixture(scope="module")
def out(tmp_path_factory, qtables):
    folder = tmp_path_factory.mktemp("repro")
    reproduce("all", folder, quick=True, qtables=qtables, progress=False)
    return folder


def test_every_figure_writes_png_and_csv(out):
    for name in FIGURES:
        assert (out / f"{name}.csv").stat().st_size > 0
        pngs = list(out.glob(f"{name}*.png"))
        assert pngs and all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_fig2_statistics_order(out):
    df = pd.read_csv(out / "fig2.csv").set_index("weights")
    assert df.loc["mixed (0.5, 0.3, 0.2)", "on_walkway"] > df.loc["target only", "on_walkway"]
    assert df.loc["target only", "targets_touched"] > df.loc["obstacle only", "targets_touched"]


def test_fig3_likelihood_peaks_near_the_truth(out):
    df = pd.read_csv(out / "fig3.csv")
    best = df.loc[df["log_likelihood"].idxmax(), ["target", "obstacle", "walkway"]].to_numpy()
    assert np.sqrt(np.mean((best - [0.5, 0.3, 0.2]) ** 2)) < 0.15


def test_fig4_errors_are_small_for_the_samplers_and_mle(out):
    df = pd.read_csv(out / "fig4.csv")
    assert set(df["estimator"]) == {"paper-ml", "paper-rml", "mle", "gridwalk", "nuts"}
    assert (df["rms"] >= 0).all()
    assert df.groupby("estimator")["rms"].mean().loc[["mle", "nuts", "gridwalk"]].max() < 0.2


def test_perturbation_probability_follows_bin_area(qtables):
    cfg = qtables.config
    rng = np.random.default_rng(0)
    near = np.full((4000, 3), 1 * 11 + 5)  # smallest non-contact bins of every module
    far = np.full((4000, 3), 10 * 11 + 0)  # the largest bins
    changed_near = (perturb_states(near, 1.0, cfg, rng) != near).mean()
    changed_far = (perturb_states(far, 1.0, cfg, rng) != far).mean()
    assert changed_near < 0.1 < 0.5 < changed_far
    assert (perturb_states(far, 0.0, cfg, rng) == far).all()


def test_unknown_figure():
    with pytest.raises(InputError, match="unknown figure"):
        reproduce(["fig9"], "unused", quick=True)
