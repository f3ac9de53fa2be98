"""Should the previous action enter the model? Held-out log score with and without it.

For each kind of recording of simulated walkers (w = 0.5, 0.3, 0.2; η = 30; 4 trials × 300
steps; seeds 0–4) the steps are encoded as ``encode`` does and three conditional-logit models
are fitted by maximum likelihood, with the module coefficients ``β = η w`` unconstrained:

* ``frequency``: one logit per action (the action frequencies);
* ``bias``: ``Σₙ βₙ Q₁⁽ⁿ⁾(s, a) + b_a`` (the model with the action bias);
* ``bias + previous``: the same plus ``c[a_{t−1}, a]`` (one logit per pair of previous and
  current action, the last action's column fixed at 0).

Each is scored by leave-one-trial-out cross-validation (steps within a trial depend on each
other): the log predictive density per held-out step, the first step of every trial left
out of all models (it has no previous action). The simulated walker chooses from its state
alone, so a gain from the previous action measures what the encoding puts into the steps.
The control ``sticky`` (exact walks in which 30 % of the actions are replaced by the
previous step's) shows the size of gain a real dependence on the previous action gives.

``--steps FILE ...`` scores encoded ``steps.csv`` files instead (a lab's own recordings; the
world recorded beside each file, or ``--world``'s), one row per file.

Usage (from the repository root)::

    python benchmarks/previous_action.py [--seeds 5] [--rates exact,90,3.3,sticky]
    python benchmarks/previous_action.py --steps steps.csv [...] [--world world.toml]

docs/real_recordings.md holds the figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.special import log_softmax

import bayes_modirl as bm
from bayes_modirl.workflow.io import state_columns

TRUE_W = np.array([0.5, 0.3, 0.2])
TRUE_ETA = 30.0


def encoded(rate: str, seed: int, q: bm.QTables):
    """The simulated walks of one seed, recorded at ``rate`` (or exact) and encoded."""
    study = bm.simulate_study(TRUE_W, TRUE_ETA, n_trials=4, n_steps=300, seed=seed, qtables=q)
    if rate == "sticky":
        steps = study.steps.copy()
        a = steps["action"].to_numpy().copy()
        rng = np.random.default_rng(seed)
        first = (steps["step"] == 0).to_numpy()
        for i in np.flatnonzero((rng.uniform(size=len(a)) < 0.3) & ~first):
            a[i] = a[i - 1]
        steps["action"] = a
        return steps
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bm.write_study(study, folder)
        if rate != "exact":
            rec = bm.tracker_recording(study, bm.Tracker(rate_hz=float(rate)), seed=seed)
            rec.to_csv(folder / "trajectories.csv", index=False)
        steps, _ = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv")
    return steps


def design(steps, q: bm.QTables):
    """Features (T, N, A), actions (T,), previous actions (T,), trial labels (T,)."""
    states = steps[state_columns(q.modules)].to_numpy()
    trial = (steps["subject"].astype(str) + ":" + steps["trial"].astype(str)).to_numpy()
    a = steps["action"].to_numpy()
    first = np.concatenate([[True], trial[1:] != trial[:-1]])
    prev = np.concatenate([[0], a[:-1]])
    keep = ~first
    return q.features(states)[keep], a[keep], prev[keep], trial[keep]


def logits(theta: np.ndarray, F: np.ndarray, prev: np.ndarray, model: str) -> np.ndarray:
    """Logits (T, A) of ``model`` at parameters ``theta``."""
    T, N, A = F.shape
    b = np.concatenate([theta[: A - 1], [0.0]])
    out = np.broadcast_to(b, (T, A)).copy()
    if model == "frequency":
        return out
    out += np.einsum("tna,n->ta", F, theta[A - 1 : A - 1 + N])
    if model == "bias + previous":
        c = theta[A - 1 + N :].reshape(A, A - 1)
        out[:, : A - 1] += c[prev]
    return out


def n_params(model: str, N: int, A: int) -> int:
    """Parameters of ``model``: action logits, module coefficients, previous-action pairs."""
    modules = N if model != "frequency" else 0
    return (A - 1) + modules + (A * (A - 1) if "previous" in model else 0)


def fit(F, a, prev, model: str) -> np.ndarray:
    """Maximum-likelihood parameters (a small ridge keeps unseen pairs finite)."""
    T, N, A = F.shape

    def nll(theta):
        lp = log_softmax(logits(theta, F, prev, model), axis=1)
        p = np.exp(lp)
        onehot = np.eye(A)[a]
        r = onehot - p  # d log-lik / d logits
        g = np.zeros_like(theta)
        g[: A - 1] = r[:, : A - 1].sum(0)
        if model != "frequency":
            g[A - 1 : A - 1 + N] = np.einsum("tna,ta->n", F, r)
        if model == "bias + previous":
            gc = np.zeros((A, A - 1))
            np.add.at(gc, prev, r[:, : A - 1])
            g[A - 1 + N :] = gc.ravel()
        ridge = 1e-3 * theta
        return -lp[np.arange(T), a].sum() + 0.5e-3 * theta @ theta, -g + ridge

    x0 = np.zeros(n_params(model, N, A))
    return minimize(nll, x0, jac=True, method="L-BFGS-B").x


def held_out(F, a, prev, trial, model: str) -> float:
    """Leave-one-trial-out log predictive density per step."""
    total = 0.0
    for label in np.unique(trial):
        test = trial == label
        theta = fit(F[~test], a[~test], prev[~test], model)
        lp = log_softmax(logits(theta, F[test], prev[test], model), axis=1)
        total += lp[np.arange(test.sum()), a[test]].sum()
    return total / len(a)


MODELS = ("frequency", "bias", "bias + previous")


def main(argv: list[str] | None = None) -> int:
    """Print a Markdown table of held-out log scores per step (mean over seeds)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--rates", default="exact,90,3.3,sticky")
    p.add_argument("--steps", type=Path, nargs="+", default=None, help="encoded steps.csv files")
    p.add_argument("--world", type=Path, default=None, help="world file of --steps")
    args = p.parse_args(argv)
    q = bm.load_qtables()
    print("| recording | frequency | bias | bias + previous | gain from the previous action |")
    print("|---|---|---|---|---|")
    for path in args.steps or []:
        world = bm.read_world(args.world) if args.world else bm.steps_world(path)
        qs = bm.load_qtables(world)
        F, a, prev, trial = design(bm.read_steps(path, qs), qs)
        s = [held_out(F, a, prev, trial, m) for m in MODELS]
        print(f"| {path} | {s[0]:.3f} | {s[1]:.3f} | {s[2]:.3f} | {s[2] - s[1]:+.3f} |")
    for rate in [] if args.steps else args.rates.split(","):
        scores = []
        for seed in range(args.seeds):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                F, a, prev, trial = design(encoded(rate, seed, q), q)
            scores.append([held_out(F, a, prev, trial, m) for m in MODELS])
            print(rate, seed, np.round(scores[-1], 3), file=sys.stderr, flush=True)
        s = np.array(scores)
        gain = s[:, 2] - s[:, 1]
        label = {"exact": "exact", "sticky": "exact, 30 % of actions repeated (control)"}.get(
            rate, f"{rate} Hz"
        )
        print(
            f"| {label} | {s[:, 0].mean():.3f} | {s[:, 1].mean():.3f} | {s[:, 2].mean():.3f} | "
            f"{gain.mean():+.3f} (seeds {gain.min():+.3f} … {gain.max():+.3f}) |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
