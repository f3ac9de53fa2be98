"""``bayes-modirl demo``: the main job on a small simulated study."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.workflow import plots
from bayes_modirl.workflow.simulate import simulate_study, write_study
from bayes_modirl.world.qtables import load_qtables


def behaviour_summary(study) -> pd.DataFrame:
    """Per-subject behaviour statistics of a simulated study (paper Fig. 2's measures)."""
    ep = study.episodes
    subj = study.steps.groupby(["subject", "trial"], sort=False).size().index.get_level_values(0)
    df = pd.DataFrame(
        {
            "subject": np.asarray(subj),
            "on_walkway": ep.on_walkway.mean(axis=1),
            "targets_touched": ep.targets_touched,
            "obstacle_contacts": ep.obstacle_contacts,
        }
    )
    return df.groupby("subject", sort=False).mean()


def run_demo(out: Path | str = "report", *, seed: int = 0) -> None:
    """Simulate three walkers with different goals, write their files and pictures, summarise."""
    t0 = time.perf_counter()
    out = Path(out)
    q = load_qtables()
    weights = np.array([[0.5, 0.3, 0.2], [0.8, 0.1, 0.1], [0.1, 0.2, 0.7]])
    study = simulate_study(
        weights, 30.0, n_subjects=3, n_trials=2, n_steps=300, seed=seed, qtables=q
    )
    write_study(study, out / "data")
    plots.plot_value_functions(q, out / "value_functions.png")
    for s in study.truth["weights"]:
        plots.plot_trajectories(
            study.trajectories, study.layout, out / f"trajectories_{s}.png", subject=s
        )
    summary = behaviour_summary(study)
    truth = pd.DataFrame(study.truth["weights"]).T
    print("Simulated study (synthetic): 3 subjects x 2 trials x 300 steps, eta = 30")
    print(pd.concat([truth, summary], axis=1).round(3).to_string())
    print(f"\nwrote {out}/ in {time.perf_counter() - t0:.1f} s")
