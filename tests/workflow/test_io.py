"""CSV formats: round trips and clear errors naming file, line and column."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow import io
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        (0.5, 0.3, 0.2), 30.0, n_subjects=2, n_trials=2, n_steps=40, seed=3, qtables=qtables
    )


def test_steps_round_trip(tmp_path, study, qtables):
    path = io.write_steps(study.steps, tmp_path / "steps.csv")
    back = io.read_steps(path, qtables)
    expected = study.steps.astype({"subject": str, "trial": str})
    pd.testing.assert_frame_equal(back, expected, check_dtype=False)
    F, a = io.steps_arrays(back, qtables)
    assert F.shape == (len(back), 3, 5) and a.shape == (len(back),)
    assert np.array_equal(F[:, 1], qtables.values[1, back["s_obstacle"].to_numpy()])


def test_study_files_round_trip(tmp_path, study):
    write_study(study, tmp_path)
    traj = io.read_trajectories(tmp_path / "trajectories.csv")
    lay = io.read_layout(tmp_path / "layout.csv")
    assert len(traj) == 2 * 2 * 41
    assert np.allclose(traj["x"], study.trajectories["x"], atol=1e-6)
    assert set(lay["kind"]) == {"target", "obstacle", "path"}
    assert (lay.loc[lay["kind"] == "path", "width"] > 0).all()


def test_qtables_csv_long_format(tmp_path, qtables):
    path = io.write_qtables_csv(qtables, tmp_path / "q.csv")
    df = pd.read_csv(path)
    assert list(df.columns) == ["module", "state", "action", "q"]
    assert len(df) == 1815
    back = df.pivot_table(index=["module", "state"], columns="action", values="q")
    assert np.allclose(back.loc["walkway"].to_numpy(), qtables.values[2], rtol=1e-9)


def _write(tmp_path, text, name="steps.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


HEADER = "subject,trial,step,action,s_target,s_obstacle,s_walkway\n"


@pytest.mark.parametrize(
    ("body", "pattern"),
    [
        (
            "S1,1,0,2,5,5,x\n",
            r"steps.csv, line 2, column 's_walkway': expected an integer, got 'x'",
        ),
        ("S1,1,0,2,5,5,60\nS1,1,1,7,5,5,60\n", r"line 3, column 'action': 7 is out of range 0..4"),
        ("S1,1,0,2,121,5,60\n", r"line 2, column 's_target': 121 is out of range 0..120"),
        ("S1,1,0,2,5,5,60\nS1,1,0,2,5,5,60\n", r"line 3: step 0 .* appears twice"),
        ("S1,1,0,2.5,5,5,60\n", r"column 'action': expected an integer, got '2.5'"),
        (",1,0,2,5,5,60\n", r"line 2, column 'subject': empty value"),
    ],
)
def test_bad_steps_name_file_line_and_column(tmp_path, body, pattern):
    with pytest.raises(InputError, match=pattern):
        io.read_steps(_write(tmp_path, HEADER + body))


def test_missing_module_column(tmp_path):
    p = _write(tmp_path, HEADER.replace(",s_walkway", "") + "S1,1,0,2,5,5\n")
    with pytest.raises(InputError, match=r"steps.csv: missing column 's_walkway'"):
        io.read_steps(p)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        io.read_steps(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="empty"):
        io.read_steps(_write(tmp_path, ""))
    with pytest.raises(InputError, match="no rows"):
        io.read_steps(_write(tmp_path, HEADER))


def test_bad_layout(tmp_path):
    p = _write(tmp_path, "trial,kind,x,y\n1,target,1,2\n1,tree,3,4\n", "layout.csv")
    with pytest.raises(
        InputError, match=r"layout.csv, line 3, column 'kind': unknown object kind 'tree'"
    ):
        io.read_layout(p)
    p = _write(tmp_path, "trial,kind,x,y,width\n1,path,0,0,\n1,path,10,0,1.5\n", "layout.csv")
    with pytest.raises(
        InputError, match=r"line 2, column 'width': path rows need a positive width"
    ):
        io.read_layout(p)
