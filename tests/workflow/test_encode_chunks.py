"""Encoding long recordings in chunks gives the steps of reading the whole file."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bayes_modirl.errors import InputError
from bayes_modirl.workflow import io
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import encode_files, encode_to_csv, iter_encoded
from bayes_modirl.workflow.io import read_csv_chunks, write_steps
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def files(tmp_path_factory, qtables):
    """A small study, with missing samples and samples out of time order within trials."""
    folder = tmp_path_factory.mktemp("chunks")
    st_ = simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.2, 0.6]],
        30.0,
        n_subjects=2,
        n_trials=3,
        n_steps=40,
        seed=2,
        qtables=qtables,
    )
    write_study(st_, folder)
    traj = pd.read_csv(folder / "trajectories.csv", dtype=str, keep_default_na=False)
    rng = np.random.default_rng(0)
    traj.loc[rng.choice(len(traj), 6, replace=False), "x"] = ""
    # shuffle the samples inside each trial (t orders them again), keeping trials together
    traj = traj.groupby(["subject", "trial"], sort=False, group_keys=False).sample(
        frac=1.0, random_state=3
    )
    traj.to_csv(folder / "trajectories.csv", index=False)
    return folder / "trajectories.csv", folder / "layout.csv"


@pytest.fixture(scope="module")
def whole(files):
    return encode_files(*files, chunk_rows=0)


def _same(a, b):
    pd.testing.assert_frame_equal(a[0], b[0])
    assert (a[1].n_trials, a[1].n_steps, a[1].dropped_samples) == (
        b[1].n_trials,
        b[1].n_steps,
        b[1].dropped_samples,
    )


@pytest.mark.parametrize("chunk_rows", [1, 2, 7, 40, 41, 42, 123, 10_000])
def test_chunked_steps_equal_the_whole_file(files, whole, chunk_rows):
    assert whole[1].n_trials == 6 and whole[1].n_dropped == 6
    _same(encode_files(*files, chunk_rows=chunk_rows), whole)


@settings(max_examples=10, deadline=None)
@given(chunk_rows=st.integers(1, 300))
def test_any_chunk_size_gives_the_same_steps(files, whole, chunk_rows):
    _same(encode_files(*files, chunk_rows=chunk_rows), whole)


def test_encode_to_csv_writes_what_the_whole_file_gives(files, whole, tmp_path):
    write_steps(whole[0], tmp_path / "whole.csv")
    report = encode_to_csv(*files, tmp_path / "chunked.csv", chunk_rows=13)
    assert (tmp_path / "chunked.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert str(report) == str(whole[1])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "chunked.csv",
        "chunked.world.toml",
        "whole.csv",
    ]


def test_chunks_are_bounded_and_keep_file_lines(files):
    sizes, labels = [], []
    for chunk in read_csv_chunks(files[0], "trajectories", 17):
        sizes.append(len(chunk))
        labels.extend(chunk.index)
        assert chunk.attrs["source"] == str(files[0])
        assert list(chunk.columns) == ["subject", "trial", "t", "x", "y", "heading"]
    assert max(sizes) == 17 and labels == list(range(sum(sizes)))
    whole = io.read_csv(files[0], "trajectories")
    assert len(whole) == sum(sizes)


def test_a_bad_value_in_a_later_chunk_names_its_line(files, tmp_path):
    lines = files[0].read_text().splitlines()
    row = lines[100].split(",")
    row[3] = "left"
    lines[100] = ",".join(row)
    bad = tmp_path / "trajectories.csv"
    bad.write_text("\n".join(lines) + "\n")
    for chunk_rows in (0, 9):
        with pytest.raises(InputError, match=r"line 101, column 'x': expected a number"):
            encode_files(bad, files[1], chunk_rows=chunk_rows)


def test_a_trial_split_in_two_places_needs_the_whole_file(files, tmp_path):
    df = pd.read_csv(files[0], dtype=str, keep_default_na=False)
    first = (df["subject"] == df["subject"].iloc[0]) & (df["trial"] == df["trial"].iloc[0])
    idx = np.flatnonzero(first)
    moved = pd.concat([df.drop(index=idx[-5:]), df.iloc[idx[-5:]]])  # its last rows at the end
    path = tmp_path / "trajectories.csv"
    moved.to_csv(path, index=False)
    with pytest.raises(InputError, match=r"trial 1 continues after rows of other trials"):
        encode_files(path, files[1], chunk_rows=50)
    _, report = encode_files(path, files[1], chunk_rows=0)  # the whole file groups it
    assert report.n_trials == 6


def test_large_files_are_read_in_chunks_by_default(files, monkeypatch):
    monkeypatch.setattr(io, "CHUNK_BYTES", 1000)
    monkeypatch.setattr(io, "CHUNK_ROWS", 11)
    chunk_sizes = []
    real = io.read_csv_chunks

    def spy(path, what, chunk_rows):
        for chunk in real(path, what, chunk_rows):
            if what == "trajectories":
                chunk_sizes.append(len(chunk))
            yield chunk

    monkeypatch.setattr(io, "read_csv_chunks", spy)
    steps, _ = iter_encoded(*files)
    assert sum(len(s) for s in steps) > 0
    assert max(chunk_sizes) == 11


def test_encode_cli_chunk_rows(files, whole, tmp_path, capsys):
    out = tmp_path / "steps.csv"
    args = ["encode", str(files[0]), str(files[1]), "--out", str(out), "--chunk-rows", "25"]
    assert main(args) == 0
    assert "encoded 6 trials" in capsys.readouterr().err
    write_steps(whole[0], tmp_path / "whole.csv")
    assert out.read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert main([*args[:-1], "-3"]) == 2
    assert "--chunk-rows: must be 0 or more" in capsys.readouterr().err


def test_a_failed_encoding_leaves_no_file(files, tmp_path):
    layout = pd.read_csv(files[1])
    layout[layout["trial"] != 3].to_csv(tmp_path / "layout.csv", index=False)
    out = tmp_path / "steps.csv"
    with pytest.raises(InputError, match="no layout for subject S01, trial 3"):
        encode_to_csv(files[0], tmp_path / "layout.csv", out, chunk_rows=10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["layout.csv"]


@pytest.mark.parametrize("chunk_rows", [1, 5, 64, 1000])
def test_steps_read_in_chunks_equal_the_whole_file(files, tmp_path, chunk_rows):
    steps = encode_files(*files)[0].assign(
        group=lambda d: np.where(d["subject"] == "S01", "a", "b")
    )
    write_steps(steps, tmp_path / "steps.csv")
    whole = io.read_steps(tmp_path / "steps.csv", chunk_rows=0)
    pd.testing.assert_frame_equal(
        io.read_steps(tmp_path / "steps.csv", chunk_rows=chunk_rows), whole
    )


def test_a_step_repeated_in_a_later_chunk_names_its_line(files, tmp_path):
    lines = (tmp_path / "steps.csv").open("w")
    steps = encode_files(*files)[0]
    body = steps.to_csv(index=False).splitlines()
    body.insert(90, body[3])  # record 3 again, on line 91
    lines.write("\n".join(body) + "\n")
    lines.close()
    for chunk_rows in (0, 7):
        with pytest.raises(InputError, match=r"line 91: step 2 of subject 'S01'.* appears twice"):
            io.read_steps(tmp_path / "steps.csv", chunk_rows=chunk_rows)
