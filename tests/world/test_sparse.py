"""Candidate action sequences between sparse samples, and their likelihood
(world/sparse.py, inference/latent.py, workflow/sparse.py)."""

import itertools
import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference.latent import latent_arrays, latent_log_likelihood
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import encode_files
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording, write_study
from bayes_modirl.workflow.sparse import fit_sparse, sparse_trials
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.sparse import candidate_sequences, lattice_unit
from bayes_modirl.world.tracker import Tracker, record

CFG = WorldConfig()
QUIET = Tracker(rate_hz=3.3, sway_m=0.0, noise_m=0.0)


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=qtables)


def test_lattice_unit_of_the_default_turns_and_a_bad_action_set():
    unit, k = lattice_unit(CFG)
    assert np.isclose(np.rad2deg(unit), 15.0)
    assert k.tolist() == [-2, -1, 0, 1, 2]
    with pytest.raises(InputError, match="multiples"):
        lattice_unit(WorldConfig(turns_deg=(-20.0, 0.0, 15.0)))


def test_the_walkers_own_actions_are_the_nearest_candidate(study):
    """Without sway or noise, the walker's decisions between two samples end exactly on
    the next sample, and the candidate that does is the walker's."""
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, QUIET, np.random.default_rng(0))
    c = candidate_sequences(t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]))
    step_of = np.minimum((t / 0.1).astype(int), 299)
    found = 0
    for j in range(c.n_intervals):
        rows = np.flatnonzero(c.interval == j)
        if not len(rows):
            continue
        n = step_of[j + 1] - step_of[j]
        true = ep.actions[0, step_of[j] + 1 : step_of[j] + 1 + n]
        best = rows[np.argmin(c.sq_dist[rows])]
        assert c.sq_dist[best] < 1e-12
        # sequences that end on the sample: the walker's is one of them
        exact = rows[c.sq_dist[rows] < 1e-12]
        assert any(np.array_equal(c.actions[r, :n], true) for r in exact)
        # and the states of its decisions are the walker's (objects are taken as collected
        # where the samples' straight path touches them, which can differ by a step)
        r = next(r for r in exact if np.array_equal(c.actions[r, :n], true))
        found += np.array_equal(c.states[r, :n], ep.states[0, step_of[j] + 1 : step_of[j] + 1 + n])
    assert found > 0.95 * c.n_intervals


@pytest.mark.parametrize(("sigma", "body_sd"), [(0.03, None), ((0.01, 0.03), None), (0.03, 0.02)])
def test_forward_algorithm_equals_the_sum_over_every_chain_of_sequences(
    study, qtables, sigma, body_sd
):
    """Independent reference: sum, over every chain of candidates that join up (the end
    heading of one interval is the start of the next), of the product of their policy and
    emission terms, started uniform over the window; the emission isotropic, or with its
    own spread along and across the path (the end's offset projected on the path's
    direction and normal at the next sample, computed here with angles); with the body's
    position uncertain, each sequence's policy term the mean over its states' draws."""
    ep = study.episodes
    t, y = record(ep.xy[1], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(3))
    keep = 6
    sd = None if body_sd is None else np.full(5, body_sd)
    c = candidate_sequences(t[:5], y[:5], study.layouts[1], CFG, 13, 0.1, keep=keep, body_sd=sd)
    arr = latent_arrays([c], qtables.features)
    w, eta, b = np.array([0.6, 0.3, 0.1]), 20.0, np.array([0.2, 0.0, 0.5, -0.3, -0.4])
    got = float(latent_log_likelihood(arr, jnp.asarray(w), eta, jnp.asarray(b), sigma))
    s_along, s_across = np.broadcast_to(sigma, 2)
    direction = np.arctan2(-c.normal[:, 0], c.normal[:, 1])[c.interval + 1]  # normal's right
    rel = np.arctan2(c.end_offset[:, 1], c.end_offset[:, 0]) - direction
    along, across = np.sqrt(c.sq_dist) * np.cos(rel), np.sqrt(c.sq_dist) * np.sin(rel)
    emission = (
        -(along**2) / (2 * s_along**2)
        - across**2 / (2 * s_across**2)
        - np.log(2 * np.pi * s_along * s_across)
    )

    states = c.states if body_sd is not None else c.states[:, None]
    R, K, S, N = states.shape
    if body_sd is not None:
        assert K > 1 and any((states[:, k] != states[:, 0]).any() for k in range(K))
    F = qtables.features(states.reshape(-1, N)).reshape(R, K, S, N, -1)
    v = np.empty(len(c.sq_dist))
    for r in range(len(v)):
        per_draw = []
        for k in range(K):
            total = 0.0
            for i in np.flatnonzero(c.mask[r]):
                z = eta * F[r, k, i].T @ w + b
                total += z[c.actions[r, i]] - np.log(np.exp(z).sum())
            per_draw.append(total)
        v[r] = np.logaddexp.reduce(per_draw) - np.log(K) + emission[r]
    by_interval = [np.flatnonzero(c.interval == j) for j in range(c.n_intervals)]
    assert not c.restart[1:].any() and all(len(g) for g in by_interval)
    terms = []
    for chain in itertools.product(*by_interval):
        if all(c.end[a] == c.start[b_] for a, b_ in itertools.pairwise(chain)):
            terms.append(sum(v[r] for r in chain) - np.log(c.window))
    assert len(terms) > 10
    want = float(np.logaddexp.reduce(terms))
    assert got == pytest.approx(want, rel=1e-4, abs=1e-3)


@pytest.mark.parametrize("sigma", [0.035, 0.01])
def test_the_sum_over_sequences_converges_within_a_few_spreads(study, qtables, sigma):
    """A 3.3 Hz recording with sway: keeping every sequence that ends within 4σ of the
    next sample gives the likelihood of keeping those within 6σ to 0.05 nats, while the
    24 nearest per start heading alone fall short by more than a nat (by tens of nats
    at σ = 3.5 cm)."""
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(4))
    w = jnp.asarray([0.5, 0.3, 0.2])

    def ll(radius: float) -> float:
        c = candidate_sequences(
            t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]), radius=radius
        )
        return float(
            latent_log_likelihood(latent_arrays([c], qtables.features), w, 30.0, None, sigma)
        )

    nearest, within4, within6 = ll(0.0), ll(4 * sigma), ll(6 * sigma)
    assert abs(within6 - within4) < 0.05
    assert within6 - nearest > (10.0 if sigma > 0.02 else 1.0)


def test_the_states_under_the_bodys_uncertainty(study):
    """With ``body_sd``, each sequence's states are observed at :data:`BODY_POINTS`
    positions of its start, whose displacements have mean 0 and covariance sd² I; with
    sd 0 every draw is the state without it, with sd 2 cm some differ."""
    from bayes_modirl.world.sparse import BODY_POINTS, _ring

    interval = np.arange(200) % 7
    sd = np.linspace(0.005, 0.03, 7)
    d = np.stack(_ring(sd, interval))  # (K, P, 2)
    assert d.shape == (BODY_POINTS, 200, 2)
    assert np.allclose(d.mean(axis=0), 0.0, atol=1e-12)
    cov = np.einsum("kpi,kpj->pij", d, d) / BODY_POINTS
    assert np.allclose(cov, sd[interval, None, None] ** 2 * np.eye(2))
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(0))
    args = (t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]))
    plain = candidate_sequences(*args, keep=4)
    zero = candidate_sequences(*args, keep=4, body_sd=np.zeros(len(t)))
    assert zero.states.shape == (len(plain.states), BODY_POINTS, *plain.states.shape[1:])
    assert all(np.array_equal(zero.states[:, k], plain.states) for k in range(BODY_POINTS))
    moved = candidate_sequences(*args, keep=4, body_sd=np.full(len(t), 0.02))
    changed = (moved.states != plain.states[:, None]).any(axis=-1)  # (R, K, S)
    share = changed[np.broadcast_to(plain.mask[:, None], changed.shape)].mean()
    assert 0.01 < share < 0.5


def test_sparse_fit_recovers_eta_where_arc_length_encoding_does_not(study, qtables, tmp_path):
    """3.3 Hz without sway: the summed-out likelihood's η is near the exact walk's
    (maximum likelihood on both), while resampling by arc length loses a third of it."""
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0), seed=2)
    offsets = list(study.episodes.heading[:, 0])
    sparse = fit_sparse(
        rec,
        study.layout,
        method="mle",
        qtables=qtables,
        position="sample",
        sigma=0.01,
        sway=False,
        action_bias=False,
        offsets=offsets,
    )
    exact = fit(study.steps, method="mle", qtables=qtables, action_bias=False).fits[0].summary
    assert len(sparse["fits"]) == 1
    sparse = sparse["fits"][0]
    ratio = sparse["eta"]["mean"] / exact["eta"]["mean"]
    assert 0.8 < ratio < 1.2
    w_exact = np.array(exact["weights"]["mean"])
    assert np.max(np.abs(np.array(sparse["weights"]["mean"]) - w_exact)) < 0.1
    assert [tr["n_steps"] for tr in sparse["trials"]] == pytest.approx([300, 300], rel=0.05)
    write_study(study, tmp_path)
    rec.to_csv(tmp_path / "rec.csv", index=False)
    arc, _ = encode_files(tmp_path / "rec.csv", tmp_path / "layout.csv")
    resampled = fit(arc, method="mle", qtables=qtables, action_bias=False).fits[0].summary
    assert resampled["eta"]["mean"] / exact["eta"]["mean"] < 0.8


def test_the_step_count_profile_finds_the_walks_count(study, qtables):
    """3.3 Hz without sway: the smoothed path misses the zigzag of the walker's turns and
    is short by more than 1.5 % of the walk's 300 steps; the likelihood's profile over
    one step ratio for both trials comes within 1 % of them (with the offsets known)."""
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0), seed=2)
    offsets = list(study.episodes.heading[:, 0])
    spline = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets, profile_steps=False,
    )  # fmt: skip
    profiled = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets,
    )  # fmt: skip
    before = np.array([tr["n_steps"] for tr in spline["fits"][0]["trials"]])
    after = np.array([tr["n_steps"] for tr in profiled["fits"][0]["trials"]])
    assert np.all(before < 0.985 * 300)
    assert np.all(np.abs(after - 300) <= 3)
    ratio = profiled["fits"][0]["step_ratio"]
    assert spline["fits"][0]["step_ratio"] is None and ratio > 1.01
    paths = [tr.path_steps for tr in sparse_trials(rec, study.layout, CFG)]
    assert after.tolist() == [round(ratio * n) for n in paths]
    assert profiled["fits"][0]["log_likelihood"] > spline["fits"][0]["log_likelihood"]
    known = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets, n_steps=[300, 301],
    )  # fmt: skip
    assert [tr["n_steps"] for tr in known["fits"][0]["trials"]] == [300, 301]


def test_sparse_fit_input_errors(study, qtables):
    rec = tracker_recording(study, QUIET, seed=2)
    with pytest.raises(InputError, match="'t' column"):
        fit_sparse(rec.drop(columns="t"), study.layout, qtables=qtables)
    with pytest.raises(InputError, match="method"):
        fit_sparse(rec, study.layout, method="gridwalk", qtables=qtables)
    with pytest.raises(InputError, match="position"):
        fit_sparse(rec, study.layout, position="head", qtables=qtables)
    with pytest.raises(InputError, match="isotropic"):
        fit_sparse(rec, study.layout, sigma=(0.01, 0.03), qtables=qtables)
    with pytest.raises(InputError, match="position='sample'"):
        fit_sparse(rec, study.layout, sway=True, qtables=qtables)
    with pytest.raises(InputError, match="sigma must be"):
        fit_sparse(rec, study.layout, sigma="big", qtables=qtables)
    with pytest.raises(InputError, match="offsets"):
        fit_sparse(rec, study.layout, method="mle", qtables=qtables, offsets=[0.0])
    with pytest.raises(InputError, match="n_steps"):
        fit_sparse(rec, study.layout, method="mle", qtables=qtables, n_steps=[300])
    with pytest.raises(InputError, match="no layout"):
        fit_sparse(rec.assign(trial=rec["trial"].astype(str) + "x"), study.layout, qtables=qtables)


def test_sparse_fit_bad_recordings_name_the_file_trial_and_line(study, qtables, tmp_path):
    """Times that go backwards, a trial of two samples, a layout without a kind that a
    module looks at: one error each, naming the file, the trial and the line; the fit
    writes nothing."""
    rec = tracker_recording(study, QUIET, seed=2)
    layout = tmp_path / "layout.csv"
    study.layout.to_csv(layout, index=False)

    def error(table, lay=layout):
        path = tmp_path / "rec.csv"
        table.to_csv(path, index=False)
        out = tmp_path / "fit.json"
        code = main(["fit-sparse", str(path), str(lay), "--method", "mle", "--out", str(out)])
        assert code == 2 and not out.exists()
        with pytest.raises(InputError) as e:
            fit_sparse(path, lay, method="mle", qtables=qtables)
        return str(e.value)

    back = rec.copy()
    back.loc[5, "t"] = back.loc[3, "t"]  # row 5 of the table: line 7 of the file
    msg = error(back)
    assert "rec.csv" in msg and "trial 1" in msg and "line 7" in msg and "not after" in msg
    first = rec["trial"] == rec["trial"].iloc[0]
    short = rec[~first | (first & (rec.index < 2))].reset_index(drop=True)
    msg = error(short)
    assert "trial 1" in msg and "2 samples" in msg and "at least 3" in msg
    no_obstacles = tmp_path / "no_obstacles.csv"
    study.layout[study.layout["kind"] != "obstacle"].to_csv(no_obstacles, index=False)
    msg = error(rec, no_obstacles)
    assert "no_obstacles.csv" in msg and "'obstacle'" in msg


def _in_a_process(*argv: str) -> subprocess.CompletedProcess:
    """Run ``python argv...`` in a process of its own. XLA's CPU compiler has failed to load
    the sparse fits' programs late in the long test process ("Failed to materialize
    symbols"), and these fits do not depend on what ran before."""
    r = subprocess.run([sys.executable, *argv], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    return r


def test_fit_sparse_cli_writes_the_fit_per_subject(tmp_path, qtables):
    """Two subjects, one short trial each: one entry per subject (a fit, or why not), the
    JSON written."""
    study = simulate_study(
        [0.5, 0.3, 0.2], 30.0, n_subjects=2, n_trials=1, n_steps=60, seed=5, qtables=qtables
    )
    write_study(study, tmp_path)
    rec = tracker_recording(study, Tracker(rate_hz=3.3), seed=5)
    rec.to_csv(tmp_path / "rec.csv", index=False)
    out = tmp_path / "fit.json"
    printed = _in_a_process(
        "-m", "bayes_modirl", "fit-sparse", str(tmp_path / "rec.csv"),
        str(tmp_path / "layout.csv"), "--method", "mle", "--out", str(out),
    ).stdout  # fmt: skip
    result = json.loads(out.read_text())
    assert [f["subject"] for f in result["fits"]] == list(study.trajectories["subject"].unique())
    # S01's one 6-second trial fixes the walker's speed poorly: the count found leaves its
    # samples to a tracker noise of centimetres, and the fit says so instead of returning
    # numbers (with its 60 steps known it fits, with a noise of 4 mm)
    s01, s02 = result["fits"]
    assert set(s01) == {"subject", "error", "seconds"} and "tracker noise" in s01["error"]
    assert "the step count may not" in s01["error"]
    assert "subject S01: not fitted: the tracker noise" in printed
    f = s02
    assert np.isclose(sum(f["weights"]["mean"]), 1.0)
    assert f["eta"]["mean"] > 0
    (trial,) = f["trials"]
    assert 0 <= trial["offset_deg"] < 15
    # the offsets summed over in the final fit, the reported one the most probable
    mix, prob = trial["offsets_deg"], trial["offset_probability"]
    assert 1 <= len(mix) <= 4 and len(prob) == len(mix)
    assert np.isclose(sum(prob), 1.0) and trial["offset_deg"] == mix[int(np.argmax(prob))]
    # the body hidden (the default): the count from one walking speed, profiled
    # within 0.98-1.06 of the smoothed path's, then up to 2 steps either side
    assert f["position"] == "hidden" and 0.5 < f["gait_hz"] < 1.5
    assert 0.98 * (1 - 2 / 58) < f["step_ratio"] < 1.06 * (1 + 2 / 62)
    assert f["speed_m_s"] == pytest.approx(trial["n_steps"] * 0.133 / 6.0, rel=1e-6)
    assert "walkway" in printed and str(out) in printed


SWAY_SEARCH = """
import json, sys
import numpy as np
from bayes_modirl.workflow.simulate import simulate_study
from bayes_modirl.workflow.sparse import SparseTrial, estimate_sway
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import load_qtables
from bayes_modirl.world.tracker import Tracker, record

q, cfg = load_qtables(), WorldConfig()
study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=q)
ep = study.episodes
t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(8))
trial = SparseTrial("S01", "1", t, y, study.layouts[0], cfg)
trial.offset = float(ep.heading[0, 0])
est = {"w": np.array([0.5, 0.3, 0.2]), "eta": 30.0, "action_bias": None}
amplitude, frequency = estimate_sway(trial, cfg, q, est)
json.dump({"amplitude": amplitude, "frequency": frequency, "xy": trial.xy.tolist()}, sys.stdout)
"""


def test_the_gait_sway_is_found_and_taken_off(study):
    """A 3.3 Hz recording with sway 2.5 cm at 0.9 Hz: the likelihood finds the frequency,
    and the samples it leaves lie nearer the walker's body path than the recorded ones
    (the search runs in a process of its own, on this module's study and recording)."""
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(8))
    found = json.loads(_in_a_process("-c", SWAY_SEARCH).stdout)
    assert found["frequency"] == pytest.approx(0.9, abs=0.03)
    assert 0.01 < found["amplitude"] < 0.035
    # the walker's body at the sample times (it walks straight between its step positions)
    u = np.minimum(t / 0.1, 300 - 1e-9)
    k = u.astype(int)
    body = ep.xy[0][k] + (u - k)[:, None] * (ep.xy[0][k + 1] - ep.xy[0][k])
    before = np.sqrt(np.mean(np.sum((y - body) ** 2, axis=1)))
    after = np.sqrt(np.mean(np.sum((np.array(found["xy"]) - body) ** 2, axis=1)))
    assert before > 0.015  # the sway's rms, 1.8 cm
    assert after < 0.6 * before


def test_fit_sparse_posterior_summary(qtables, tmp_path):
    """NUTS on one short recording, by ``bayes-modirl fit-sparse`` in a process of its own
    (XLA's CPU compiler has failed to load this sampler late in a long test process, and
    the fit does not depend on what ran before): weights on the simplex with their HDI
    around the mean, η, the action bias and σ summarised, sampler diagnostics reported."""
    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=1, n_steps=90, seed=7, qtables=qtables)
    write_study(study, tmp_path)
    tracker_recording(study, Tracker(rate_hz=3.3), seed=7).to_csv(tmp_path / "rec.csv", index=False)
    out = tmp_path / "fit.json"
    _in_a_process(
        "-m", "bayes_modirl", "fit-sparse", str(tmp_path / "rec.csv"),
        str(tmp_path / "layout.csv"), "--method", "nuts", "--position", "sample",
        "--draws", "150", "--warmup", "150", "--seed", "1", "--out", str(out),
    )  # fmt: skip
    result = json.loads(out.read_text())
    assert result["method"] == "nuts"
    (f,) = result["fits"]
    w = f["weights"]
    assert np.isclose(sum(w["mean"]), 1.0, atol=1e-6)
    bounds = zip(w["hdi_low"], w["mean"], w["hdi_high"], strict=True)
    assert all(lo <= m <= hi for lo, m, hi in bounds)
    assert all(s > 0 for s in w["sd"])
    assert f["eta"]["hdi_low"] < f["eta"]["mean"] < f["eta"]["hdi_high"]
    assert len(f["action_bias"]["mean"]) == 5
    assert np.isclose(sum(f["action_bias"]["mean"]), 0.0, atol=1e-5)
    assert f["sigma"] == {"mean": 0.035}
    d = f["diagnostics"]
    assert d["n_chains"] == 2 and d["n_draws"] == 150 and d["divergences"] is not None


@pytest.mark.parametrize(
    ("text", "message"),
    [("1,2,3", "ALONG,ACROSS"), ("0.01,-1", "positive"), ("x", "expected a number")],
)
def test_fit_sparse_cli_rejects_a_bad_sigma(text, message, tmp_path, capsys):
    args = ["fit-sparse", str(tmp_path / "r.csv"), str(tmp_path / "l.csv"), "--sigma", text]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_fit_sparse_cli_sigma_along_and_across():
    from bayes_modirl.workflow.cli import _spread

    assert _spread("0.01,0.035") == (0.01, 0.035)
    assert _spread("0.02") == 0.02


HIDDEN_FIT = """
import json, sys, warnings
import numpy as np
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording
from bayes_modirl.workflow.sparse import fit_sparse
from bayes_modirl.world.qtables import load_qtables
from bayes_modirl.world.tracker import Tracker

q = load_qtables()
study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=q)
rec = tracker_recording(study, Tracker(rate_hz=3.3), seed=2)
known = {"offsets": list(study.episodes.heading[:, 0]), "n_steps": [300, 300]}
warnings.simplefilter("ignore")
out = {
    "hidden": fit_sparse(rec, study.layout, qtables=q, **known)["fits"][0],
    "sample": fit_sparse(rec, study.layout, method="mle", position="sample", qtables=q,
                         **known)["fits"][0],
    "exact": fit(study.steps, method="mle", qtables=q).fits[0].summary,
}
json.dump(out, sys.stdout, default=float)
"""


def test_the_body_and_gait_hidden(study):
    """A 3.3 Hz recording with sway 2.5 cm at 0.9 Hz and 3 mm noise, fitted with the body
    and the gait hidden (the default; Laplace draws; offsets and counts known, in a
    process of its own): the gait frequency is found, the noise comes out at millimetres
    (not the sway's centimetres), and the weights and η lie nearer the exact walk's than
    with every interval started at its recorded sample; the summary has its intervals."""
    fits = json.loads(_in_a_process("-c", HIDDEN_FIT).stdout)
    hidden, sample, exact = fits["hidden"], fits["sample"], fits["exact"]
    assert hidden["position"] == "hidden" and sample["gait_hz"] is None
    assert hidden["gait_hz"] == pytest.approx(0.9, abs=0.03)
    assert 0.002 < hidden["sigma"]["mean"] < 0.008
    w_exact = np.array(exact["weights"]["mean"])
    errors = {k: np.abs(np.array(f["weights"]["mean"]) - w_exact).max() for k, f in fits.items()}
    assert errors["hidden"] < min(0.08, errors["sample"])
    eta = {k: fits[k]["eta"]["mean"] / exact["eta"]["mean"] for k in ("hidden", "sample")}
    assert abs(eta["hidden"] - 1) < min(0.2, abs(eta["sample"] - 1))
    w = hidden["weights"]
    bounds = zip(w["hdi_low"], w["mean"], w["hdi_high"], strict=True)
    assert all(lo < m < hi for lo, m, hi in bounds)
    assert hidden["sigma"]["hdi_low"] < hidden["sigma"]["mean"] < hidden["sigma"]["hdi_high"]
    assert hidden["diagnostics"] is None and np.isfinite(hidden["log_likelihood"])
