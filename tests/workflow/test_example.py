"""The bundled example study is what its documented seed makes."""

import json

import pandas as pd

from bayes_modirl.workflow.example import EXAMPLE_DIR, GROUP_SIZE, write_example


def test_bundled_example_is_reproducible(tmp_path, qtables):
    write_example(tmp_path, qtables=qtables)
    for name in ("trajectories.csv", "layout.csv", "subjects.csv", "truth.json", "README.md"):
        assert (tmp_path / name).read_bytes() == (EXAMPLE_DIR / name).read_bytes(), name


def test_example_is_labelled_and_grouped():
    truth = json.loads((EXAMPLE_DIR / "truth.json").read_text())
    assert truth["synthetic"] is True
    subjects = pd.read_csv(EXAMPLE_DIR / "subjects.csv")
    assert subjects["group"].value_counts().to_dict() == {"A": GROUP_SIZE, "B": GROUP_SIZE}
    assert "synthetic" in (EXAMPLE_DIR / "README.md").read_text().lower()
