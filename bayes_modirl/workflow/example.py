"""The bundled example study (package data, :data:`EXAMPLE_DIR`): synthetic, made by the simulator.

Twelve subjects walk four trials each in fresh layouts. Six are in group ``A`` and six in group
``B``; each group has its own population weights, and each subject's weights and η scatter
around them (logistic-normal, like the default hierarchical model). Everything is fixed by
:data:`EXAMPLE_SEED`; ``bayes-modirl example --out DIR`` rebuilds the files byte for byte.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.workflow.files import staged_folder, write_json, write_text
from bayes_modirl.workflow.simulate import simulate_study
from bayes_modirl.world.qtables import QTables, load_qtables

EXAMPLE_SEED = 2013
#: Population weights (target, obstacle, walkway) of the two groups.
GROUP_WEIGHTS = {"A": (0.5, 0.3, 0.2), "B": (0.25, 0.25, 0.5)}
GROUP_SIZE = 6
N_TRIALS = 4
N_STEPS = 300
ETA = 30.0
#: Between-subject spread: sd of the log-weights (logistic-normal) and of log η.
SUBJECT_SD = 0.25
ETA_LOG_SD = 0.15
#: Decimals the drawn weights and η are rounded to (see :func:`example_weights`).
TRUTH_DECIMALS = 10


def _example_dir() -> Path:
    """The bundled study's folder inside the installed package (``bayes_modirl/data/example``;
    in the repository, ``data/example``, which ``bayes_modirl/data`` links to)."""
    folder = resources.files("bayes_modirl").joinpath("data", "example")
    # pip installs the package as plain files, so the resource is a real folder
    return folder if isinstance(folder, Path) else Path(str(folder))


#: Folder of the bundled example study, shipped inside the package (read only: never write here).
EXAMPLE_DIR: Path = _example_dir()

_README = """# Example study (synthetic)

**These data are synthetic.** They were made by the bayes_modirl simulator, not recorded from
people, so that the true module weights are known. Rebuild them with

    bayes-modirl example --out example

(seed {seed}). Twelve subjects (S01-S12) walk {trials} trials of {steps} steps (about 40 m)
each, every trial in a freshly sampled layout of 20 targets and 20 obstacles along a straight
walkway 1.5 m wide.

| file | contents |
|---|---|
| `trajectories.csv` | subject, trial, t (s), x, y (m), heading (rad) |
| `layout.csv` | subject, trial, kind (target/obstacle/path), x, y, radius, width |
| `subjects.csv` | subject, group |
| `truth.json` | the true weights and eta of every subject, and the group populations |

Groups: A (population weights target/obstacle/walkway = {a}) and B ({b}). Subject weights are
softmax(log w_group + {sd} z) with z standard normal, eta = {eta:g} exp({esd} z).
"""


def example_weights(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Subject weights (S, N), η (S,) and group labels of the example study.

    The draws are rounded to ``TRUTH_DECIMALS`` decimals (the weights then renormalised, an
    exactly rounded operation): ``np.exp`` and ``np.log`` may differ in the last bit between
    CPUs, and the rounding keeps such differences out of the bundled files.
    """
    weights, etas, groups = [], [], []
    for g, w in GROUP_WEIGHTS.items():
        logits = np.log(np.asarray(w))[None] + SUBJECT_SD * rng.standard_normal((GROUP_SIZE, 3))
        e = np.exp(logits)
        w_ = np.round(e / e.sum(axis=1, keepdims=True), TRUTH_DECIMALS)
        weights.append(w_ / w_.sum(axis=1, keepdims=True))
        etas.append(
            np.round(ETA * np.exp(ETA_LOG_SD * rng.standard_normal(GROUP_SIZE)), TRUTH_DECIMALS)
        )
        groups += [g] * GROUP_SIZE
    return np.concatenate(weights), np.concatenate(etas), groups


def write_example(out: Path | str, qtables: QTables | None = None) -> Path:
    """Simulate the example study and write its files into ``out`` (all or nothing).

    Parameters
    ----------
    out
        Folder to write (created if needed; files of the same names are replaced).
    qtables
        Unit Q-tables of the default world (default:
        :func:`~bayes_modirl.world.qtables.load_qtables`).

    Returns
    -------
    pathlib.Path
        ``out``. Its files equal those of :data:`EXAMPLE_DIR` byte for byte.
    """
    rng = np.random.default_rng(EXAMPLE_SEED)
    w, eta, groups = example_weights(rng)
    study = simulate_study(
        w,
        eta,
        n_subjects=len(w),
        n_trials=N_TRIALS,
        n_steps=N_STEPS,
        seed=EXAMPLE_SEED,
        qtables=qtables or load_qtables(),
    )
    subjects = pd.DataFrame({"subject": list(study.truth["weights"]), "group": groups})
    truth = {
        **study.truth,
        "groups": dict(zip(subjects["subject"], groups, strict=True)),
        "group_weights": {
            g: dict(zip(study.truth["modules"], w_, strict=True)) for g, w_ in GROUP_WEIGHTS.items()
        },
        "subject_sd": SUBJECT_SD,
        "eta_log_sd": ETA_LOG_SD,
    }
    with staged_folder(out) as stage:
        study.trajectories.to_csv(stage / "trajectories.csv", index=False, float_format="%.6f")
        study.layout.to_csv(stage / "layout.csv", index=False, float_format="%.6f")
        subjects.to_csv(stage / "subjects.csv", index=False)
        write_json(stage / "truth.json", truth)
        write_text(
            stage / "README.md",
            _README.format(
                seed=EXAMPLE_SEED,
                trials=N_TRIALS,
                steps=N_STEPS,
                a=GROUP_WEIGHTS["A"],
                b=GROUP_WEIGHTS["B"],
                sd=SUBJECT_SD,
                eta=ETA,
                esd=ETA_LOG_SD,
            ),
        )
    return Path(out)
