"""Gridwalk against NUTS: the N-module data sets and the comparison table."""

import math

import numpy as np
import pytest

from bayes_modirl.inference import fit_mle
from bayes_modirl.workflow.sampler_comparison import (
    _object_states,
    compare_samplers,
    extra_module_data,
)


@pytest.mark.parametrize("n", [3, 5, 8])
def test_extra_module_data_shapes_and_names(qtables, n):
    w = np.full(n, 1 / n)
    F, actions, modules = extra_module_data(w, n_steps=350, seed=1, qtables=qtables)
    assert F.shape == (350, n, 5) and actions.shape == (350,)
    assert modules[:3] == ("target", "obstacle", "walkway") and len(set(modules)) == n
    if n > 3:
        assert modules[3:5] == ("target-2", "obstacle-2")
        # extra modules reuse the unit Q-tables of their kind (rows of the table)
        rows = {tuple(r) for r in qtables.values[0]}
        assert all(tuple(r) in rows for r in F[:, 3])


def test_extra_modules_carry_their_weight(qtables):
    """Recovery on a long data set: the extra modules are part of the model's likelihood."""
    w = np.array([0.3, 0.15, 0.15, 0.25, 0.15])
    F, actions, _ = extra_module_data(w, n_steps=3000, seed=2, qtables=qtables)
    est = fit_mle(F, actions, eta=30.0)
    assert est.converged
    assert np.all(np.abs(est.w - w) < 4 * est.w_sd), (est.w, est.w_sd)
    # and the data know the difference between the extra target module and the first one
    swapped = fit_mle(F[:, [3, 1, 2, 0, 4]], actions, eta=30.0)
    assert swapped.log_likelihood == pytest.approx(est.log_likelihood)  # same model, relabelled
    np.testing.assert_allclose(swapped.w, est.w[[3, 1, 2, 0, 4]], atol=1e-5)


def test_touched_targets_vanish(qtables):
    cfg = qtables.config
    # a straight walk along +x through a target at x = 1 and past another at x = 3, y = 1
    xy = np.stack([np.linspace(0, 4, 31), np.zeros(31)], axis=1)[None]
    heading = np.zeros((1, 31))
    objects = np.array([[[1.0, 0.0], [3.0, 1.0]]])
    kept = _object_states(xy, heading, objects, vanish=False, cfg=cfg)
    gone = _object_states(xy, heading, objects, vanish=True, cfg=cfg)
    contact = np.flatnonzero(kept[0] // cfg.n_heading_bins == 0)
    assert contact.size  # the walk passes through the first target
    # as for the walker, a target touched on arrival is gone from that step's observation
    # on: before it both see the first target, from then on only the kept one does
    first = contact[0]
    assert np.array_equal(gone[0, :first], kept[0, :first])
    assert gone[0, first] // cfg.n_heading_bins > 0  # the next target, not a contact
    assert not np.any(gone[0] // cfg.n_heading_bins == 0)


@pytest.mark.slow  # compiles NUTS and two Gridwalk configurations; notebook 03 runs it quick
def test_compare_samplers_small(qtables):
    table = compare_samplers(
        n_modules=(3,),
        deltas=(0.25,),
        datasets=1,
        n_steps=200,
        gridwalk={"draws": 300, "warmup": 100, "chains": 2},
        nuts={"draws": 150, "warmup": 150, "chains": 2},
        seed=0,
        qtables=qtables,
        progress=False,
    )
    assert list(table["sampler"]) == ["nuts", "gridwalk", "gridwalk"]
    gw = table[table["sampler"] == "gridwalk"]
    assert set(gw["proposal"]) == {"neighbour", "uniform"}
    assert (gw["grid_points"] == math.comb(4 + 2, 2)).all()
    assert (table["ess_per_second"] > 0).all() and (table["seconds"] > 0).all()
    # the exact grid posterior of 15 points: Gridwalk's mean is close to it
    assert (gw["rms_vs_exact"] < 0.05).all()
    assert np.isfinite(gw["grid_bias"]).all()
