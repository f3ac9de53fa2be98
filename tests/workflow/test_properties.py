"""Property-based tests (hypothesis) of the CSV readers, the encoder and the command line.

Valid files are generated the way users' tools write them — columns in any order, extra
columns, blank lines, quoted fields (commas, quotes, line breaks), numbers written ``3``,
``+3``, ``3.0`` or padded with spaces, several spellings of a missing value — and read back:
the result must equal what was written. Then one corruption is applied (a missing or
repeated column, a bad cell of each kind, a ragged row, bytes that are not UTF-8, a
duplicated step, an empty or header-only file, ...) and the reader must raise the package's
own :class:`~bayes_modirl.errors.InputError`, its message naming the file and then the
corrupted line (as an editor numbers it, the header being line 1) and/or column. The encoder
is checked against the documented resampling rule and on studies that cannot be encoded; the
CLI must turn all of these into exit status 2 with one line on stderr, writing nothing to
``--out``.

Number of examples, fixed by the constants below: 100 per round trip (each format); 50 per
encoder property and for a successful CLI encode; 15 per corruption case (34 reader cases,
9 unencodable studies); 5 per command-line case (43 cases) — 1,360 examples in all. They
are derandomized and no example database is kept, so every run, locally and in CI, tries
the same examples. The whole file takes about 40 s (it runs on one core).
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import math
import re
import string
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bayes_modirl.workflow.fit  # noqa: F401  (imported once here, not in a CLI example)
from bayes_modirl.errors import InputError
from bayes_modirl.workflow import io
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import MAX_STEPS, encode_files
from bayes_modirl.world.config import WorldConfig

#: Examples per round-trip property (each format).
MAX_EXAMPLES = 100
#: Examples per encoder property (and for the CLI writing what the encoder returns).
ENCODER_EXAMPLES = 50
#: Examples per corruption case: each (format, corruption) pair, each unencodable study.
CASE_EXAMPLES = 15
#: Examples per command-line case.
CLI_EXAMPLES = 5


def fixed(n: int) -> settings:
    """``n`` examples, the same on every run: derandomized, no example database, no deadline
    (CI machines vary). No test here uses a function-scoped fixture: each example makes its
    own temporary folder, so that health check is not needed, nor suppressed."""
    return settings(
        max_examples=n,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )


CFG = WorldConfig()
STATES = io.state_columns(CFG.modules)
STRAIGHT = int(np.flatnonzero(CFG.turns_rad == 0)[0])

# ----------------------------------------------------------------------------------------
# a CSV file as rows of cell text, rendered with blank lines and non-UTF-8 bytes

#: Stands for bytes that are not UTF-8 until the file is rendered (no generated text has ~).
BAD_BYTES_MARK = "~bad~"


@dataclass
class Table:
    """A CSV file before rendering: header and rows of cell text, blank lines between."""

    header: list[str]
    rows: list[list[str]]
    #: blank lines before the header, before each row and at the end (len(rows) + 2)
    blanks: list[str]
    bad_bytes: bytes = b"\xff"


def render(table: Table) -> tuple[bytes, list[int], int]:
    """The file's bytes, the line each row starts on, and the header's line."""
    if not table.header:
        return table.blanks[0].encode(), [], 0
    parts, starts, line = [], [], 1
    for k, record in enumerate([table.header, *table.rows]):
        parts.append(table.blanks[k])
        line += table.blanks[k].count("\n")
        starts.append(line)
        buf = _io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(record)
        parts.append(buf.getvalue())
        line += buf.getvalue().count("\n")
    parts.append(table.blanks[-1])
    data = "".join(parts).encode()
    return data.replace(BAD_BYTES_MARK.encode(), table.bad_bytes), starts[1:], starts[0]


def write(folder: Path, name: str, table: Table) -> Path:
    path = folder / name
    path.write_bytes(render(table)[0])
    return path


# ----------------------------------------------------------------------------------------
# cell values and their spellings

IDENT = (
    st.text(string.ascii_letters + string.digits + " _-.,;:'\"/()éß漢\n", min_size=1, max_size=6)
    .map(str.strip)
    .filter(bool)
)
NOTE = st.text(string.ascii_letters + string.digits + " ,\"'\n", max_size=5)
MISSING = st.sampled_from(["", "nan", "NaN", "NA", "na", "null", "NULL", "  "])
BLANK = st.sampled_from(["", "", "", "", "\n", "\n\n", "   \n"])
#: Every integer a float holds exactly (steps may be any such integer, negative included).
STEP = st.one_of(st.integers(0, 300), st.integers(-(2**53) + 1, 2**53 - 1))
FINITE = st.floats(allow_nan=False, allow_infinity=False)


def pad(s: str) -> st.SearchStrategy[str]:
    return st.sampled_from([s, f" {s}", f"{s} ", f"  {s}  "])


def maybe_missing(values: st.SearchStrategy[float]) -> st.SearchStrategy[float]:
    return st.one_of(values, st.just(math.nan))


@st.composite
def cell_text(draw, kind: str, value) -> str:
    """How a value of a column kind is written (``value`` nan: a missing number)."""
    if kind in ("text", "text?"):  # (text?: may be empty, as a layout's shared rows' subject)
        return draw(pad(value))
    if kind == "int":
        forms = [str(value), f"{value}.0", f" {value}", f"{value} "]
        return draw(st.sampled_from(forms + ([f"+{value}"] if value >= 0 else [])))
    if kind == "kind":
        return draw(pad(draw(st.sampled_from([value, value.upper(), value.title()]))))
    if math.isnan(value):
        return draw(MISSING)
    return draw(st.sampled_from([repr(value), f"{value:.17g}", f"{value:.17E}", f" {value!r}"]))


# ----------------------------------------------------------------------------------------
# the three formats


@dataclass
class Format:
    """A CSV format: its reader, what each column holds, the corruptions to try.

    ``kinds``: column → ``text`` (non-empty), ``int``, ``float``, ``float?`` (may be
    missing) or ``kind`` (a layout object kind); ``ranges``: the valid range of bounded
    integer columns; ``output``: the reader's columns, given the file's.
    """

    name: str
    read: Callable[[Path], pd.DataFrame]
    kinds: dict[str, str]
    required: list[str]
    output: Callable[[list[str]], list[str]]
    records: Callable[[str], st.SearchStrategy[list[dict]]]
    corruptions: list[str]
    ranges: dict[str, tuple[int, int]] = field(default_factory=dict)


COMMON = ["drop column", "long row", "short row", "not UTF-8", "repeat column"]
COMMON += ["empty", "header only", "bad text"]


@st.composite
def steps_records(draw, what: str = "") -> list[dict]:
    """Rows of ``steps.csv``; with ``two groups``: a group column, a subject with two rows."""
    with_group = what == "two groups" or draw(st.booleans())
    records = []
    for n, subject in enumerate(draw(st.lists(IDENT, min_size=1, max_size=3, unique=True))):
        group = draw(IDENT)
        for trial in draw(st.lists(IDENT, min_size=1, max_size=2, unique=True)):
            least = 2 if what == "two groups" and n == 0 else 1
            for step in draw(st.lists(STEP, min_size=least, max_size=4, unique=True)):
                r = {"subject": subject, "trial": trial, "step": step}
                r["action"] = draw(st.integers(0, CFG.n_actions - 1))
                for c in STATES:
                    r[c] = draw(st.integers(0, CFG.n_states - 1))
                if with_group:
                    r["group"] = group
                records.append(r)
    return draw(st.permutations(records))


@st.composite
def trajectory_records(draw, what: str = "") -> list[dict]:
    optional = draw(st.sets(st.sampled_from(["t", "heading"])))
    records = []
    for subject in draw(st.lists(IDENT, min_size=1, max_size=2, unique=True)):
        for trial in draw(st.lists(IDENT, min_size=1, max_size=2, unique=True)):
            for _ in range(draw(st.integers(1, 4))):
                r = {"subject": subject, "trial": trial}
                for c in ("x", "y", *sorted(optional)):
                    r[c] = draw(maybe_missing(FINITE))
                records.append(r)
    return records


@st.composite
def layout_records(draw, what: str = "") -> list[dict]:
    """Rows of ``layout.csv``; corruptions of widths get a path row, of radii a radius."""
    with_subject = draw(st.booleans())
    with_radius = what == "bad float?" or draw(st.booleans())
    records = []
    for trial in draw(st.lists(IDENT, min_size=1, max_size=3, unique=True)):
        subject = draw(IDENT)
        for _ in range(draw(st.integers(1, 4))):
            kind = draw(st.sampled_from(io.LAYOUT_KINDS))
            if what in ("drop width", "bad width") and not records:
                kind = "path"
            r = {"trial": trial, "kind": kind, "x": draw(FINITE), "y": draw(FINITE)}
            if with_subject:
                r["subject"] = subject
            if with_radius:
                r["radius"] = draw(maybe_missing(FINITE))
            if kind == "path":  # path rows need a positive width; others may have any
                r["width"] = draw(st.floats(min_value=1e-300, allow_infinity=False))
            else:
                r["width"] = draw(maybe_missing(FINITE))
            records.append(r)
    if not any(r["kind"] == "path" for r in records) and draw(st.booleans()):
        for r in records:  # without path rows the width column is optional
            del r["width"]
    return records


STEPS = Format(
    "steps.csv",
    io.read_steps,
    {"subject": "text", "trial": "text", "step": "int", "action": "int"}
    | dict.fromkeys(STATES, "int")
    | {"group": "text"},
    ["subject", "trial", "step", "action", *STATES],
    lambda cols: [*STEPS.required, *(["group"] if "group" in cols else [])],
    steps_records,
    [*COMMON, "bad int", "out of range", "duplicate row", "two groups"],
    {"action": (0, CFG.n_actions - 1)} | dict.fromkeys(STATES, (0, CFG.n_states - 1)),
)
TRAJECTORIES = Format(
    "trajectories.csv",
    io.read_trajectories,
    {"subject": "text", "trial": "text"} | dict.fromkeys(["x", "y", "t", "heading"], "float?"),
    ["subject", "trial", "x", "y"],
    lambda cols: ["subject", "trial", *(c for c in ("x", "y", "t", "heading") if c in cols)],
    trajectory_records,
    [*COMMON, "bad float?"],
)
LAYOUT = Format(
    "layout.csv",
    io.read_layout,
    {"subject": "text?", "trial": "text", "kind": "kind", "x": "float", "y": "float"}
    | {"radius": "float?", "width": "float?"},
    ["trial", "kind", "x", "y"],
    lambda cols: [
        *(["subject"] if "subject" in cols else []),
        *("trial", "kind", "x", "y"),
        *(c for c in ("radius", "width") if c in cols),
    ],
    layout_records,
    [*COMMON, "bad kind", "bad float", "bad float?", "bad width", "drop width"],
)
FORMATS = [STEPS, TRAJECTORIES, LAYOUT]
CASES = [(f, what) for f in FORMATS for what in f.corruptions]


def case_id(case) -> str:
    return f"{case[0].name}-{case[1].replace(' ', '-').replace('?', '-or-missing')}"


@st.composite
def tables(draw, fmt: Format, what: str = "") -> tuple[Table, list[dict]]:
    """A valid file of a format, and the records it holds."""
    records = draw(fmt.records(what))
    columns = list(records[0])
    extra = draw(st.lists(st.sampled_from(["note", "", " ", "comment"]), unique=True, max_size=2))
    header = draw(st.permutations(columns + extra))
    rows = []
    for r in records:
        rows.append(
            [
                draw(cell_text(fmt.kinds[c], r[c])) if c in r else draw(NOTE.filter(str.strip))
                for c in header
            ]
        )
    header = [draw(pad(c)) if c.strip() else c for c in header]
    blanks = draw(st.lists(BLANK, min_size=len(rows) + 2, max_size=len(rows) + 2))
    return Table(header, rows, blanks), records


# ----------------------------------------------------------------------------------------
# corruptions


@dataclass
class Expect:
    """What the error must name: the line of a data row, of the header or of the bad bytes;
    a column; some text."""

    row: int | None = None
    header: bool = False
    bad_bytes: bool = False
    column: str | None = None
    text: str = ""

    def line(self, table: Table) -> int | None:
        _, starts, header_line = render(table)
        if self.bad_bytes:
            text = render(replace(table, bad_bytes=BAD_BYTES_MARK.encode()))[0].decode()
            return text[: text.index(BAD_BYTES_MARK)].count("\n") + 1
        if self.header:
            return header_line
        return None if self.row is None else starts[self.row]


NON_NUMBERS = st.sampled_from(
    ["abc", "x1", "1x", "--1", "0x1F", "1_000", "½", "1,5", "1.2.3", "True", "e5", "١٢", "#"]
)
NOT_FINITE = st.sampled_from(["inf", "-inf", "Infinity", "1e400", "-1e999"])
#: Integers a float cannot hold exactly, written out or as floats.
HUGE = st.one_of(
    st.integers(2**53, 10**40).flatmap(lambda v: st.sampled_from([str(v), f"-{v}"])),
    st.sampled_from(["1e20", "-9.3e18", "1e300"]),
)
FRACTION = st.floats(-1e6, 1e6).filter(lambda v: v != round(v)).map(repr)


def bad_values(what: str, fmt: Format, column: str) -> st.SearchStrategy[str]:
    """Text that is wrong in a column, for each kind of bad cell."""
    if what == "bad text":
        return st.sampled_from(["", "   "])
    if what == "bad kind":
        return st.one_of(
            st.sampled_from(["", "tree", "targets", "paths", "wall", "obstacle s"]),
            IDENT.filter(lambda s: s.lower() not in io.LAYOUT_KINDS),
        )
    if what == "bad width":  # on a path row
        return st.sampled_from(["", "0", "-0", "-1.5", "nan", "NA", "-inf", "abc", "-1e-300"])
    if what == "bad int":
        return st.one_of(NON_NUMBERS, NOT_FINITE, HUGE, FRACTION, st.sampled_from(["", "nan"]))
    if what == "out of range":
        low, high = fmt.ranges[column]
        bad = st.one_of(st.integers(high + 1, 2**53 - 1), st.integers(-(2**53) + 1, low - 1))
        return bad.map(str)
    if what == "bad float":
        return st.one_of(NON_NUMBERS, NOT_FINITE, st.sampled_from(["", "nan", "NA"]))
    return st.one_of(NON_NUMBERS, NOT_FINITE, st.sampled_from(["N/A", "none", "-"]))


def cell_fits(what: str, fmt: Format, column: str, record: dict) -> bool:
    """Whether a cell can take this kind of bad value."""
    kind = fmt.kinds.get(column)
    path_width = column == "width" and record.get("kind") == "path"
    return {
        "bad text": kind == "text",
        "bad kind": kind == "kind",
        "bad int": kind == "int",
        "out of range": column in fmt.ranges,
        "bad float": kind == "float",
        "bad float?": kind == "float?" and not path_width,
        "bad width": path_width,
    }[what]


def strict(fmt: Format, column: str, record: dict) -> bool:
    """Whether an empty cell in this column of this row is an error."""
    kind = fmt.kinds.get(column)
    if kind is None:
        return False
    return not kind.endswith("?") or (column == "width" and record.get("kind") == "path")


@st.composite
def corrupted(draw, fmt: Format, what: str) -> tuple[Table, Expect]:
    """A file of a format with one thing wrong, and what its error must name."""
    table, records = draw(tables(fmt, what))
    header = [c.strip() for c in table.header]
    known = [i for i, c in enumerate(header) if c in fmt.kinds]
    rows = [list(row) for row in table.rows]
    r = draw(st.integers(0, len(rows) - 1))

    if what in ("drop column", "drop width"):
        names = fmt.required if what == "drop column" else ["width"]
        j = draw(st.sampled_from([i for i in known if header[i] in names]))
        dropped = replace(
            table,
            header=[c for i, c in enumerate(table.header) if i != j],
            rows=[[v for i, v in enumerate(row) if i != j] for row in rows],
        )
        text = "missing column" if what == "drop column" else "'path' rows need a 'width'"
        return dropped, Expect(column=header[j], text=text)
    if what.startswith("bad") or what == "out of range":
        cells = [
            (i, j)
            for i in range(len(rows))
            for j in known
            if cell_fits(what, fmt, header[j], records[i])
        ]
        i, j = draw(st.sampled_from(cells))
        rows[i][j] = draw(bad_values(what, fmt, header[j]))
        return replace(table, rows=rows), Expect(row=i, column=header[j])
    if what == "long row":
        rows[r].append(draw(NOTE))
        return replace(table, rows=rows), Expect(row=r, text="fields")
    if what == "short row":
        last = max(i for i, c in enumerate(header) if strict(fmt, c, records[r]))
        # (a row cut to one blank cell would be a blank line, which readers skip)
        keep = [m for m in range(1, last + 1) if m > 1 or rows[r][0].strip()]
        rows[r] = rows[r][: draw(st.sampled_from(keep))]
        return replace(table, rows=rows), Expect(row=r)
    if what == "not UTF-8":
        bad = draw(st.sampled_from([b"\xff", b"\xe9", b"\xc3(", b"\xe2\x82", b"\x80abc"]))
        j = draw(st.integers(0, len(header) - 1))
        if draw(st.booleans()):
            rows[r][j] += BAD_BYTES_MARK
            table = replace(table, rows=rows)
        else:
            names = list(table.header)
            names[j] += BAD_BYTES_MARK
            table = replace(table, header=names)
        return replace(table, bad_bytes=bad), Expect(bad_bytes=True, text="not UTF-8")
    if what == "repeat column":
        j = draw(st.sampled_from(known))
        k = draw(st.integers(0, len(header)))
        new_rows = [[*row[:k], row[j], *row[k:]] for row in rows]
        new_header = [*table.header[:k], draw(pad(header[j])), *table.header[k:]]
        return replace(table, header=new_header, rows=new_rows), Expect(
            header=True, column=header[j], text="more than once"
        )
    if what == "empty":
        blank = draw(st.sampled_from(["", "\n", "\n\n  \n", "   "]))
        return Table([], [], [blank]), Expect(text="empty")
    if what == "header only":
        blanks = table.blanks[:1] + table.blanks[-1:]
        return replace(table, rows=[], blanks=blanks), Expect(text="no rows")
    if what == "duplicate row":
        k = draw(st.integers(r + 1, len(rows)))
        rows.insert(k, list(rows[r]))
        blanks = [*table.blanks[: k + 1], "", *table.blanks[k + 1 :]]
        return replace(table, rows=rows, blanks=blanks), Expect(row=k, text="appears twice")
    assert what == "two groups"  # one row of a subject with several rows names another group
    subjects = [rec["subject"] for rec in records]
    r = draw(st.sampled_from([i for i, s in enumerate(subjects) if subjects.count(s) > 1]))
    rows[r][header.index("group")] = records[r]["group"] + "+"
    return replace(table, rows=rows), Expect(column="group", text="more than one group")


def check_message(message: str, path: Path, line: int | None, expect: Expect) -> None:
    """The message names the file, then the line and/or column the error is about."""
    assert message.startswith(str(path)), message
    if line is not None:
        assert re.match(rf"{re.escape(str(path))}, line {line}[,:]", message), (line, message)
    if expect.column is not None:
        assert repr(expect.column) in message, (expect.column, message)
    assert expect.text in message, (expect.text, message)


# ----------------------------------------------------------------------------------------
# readers


def plain(values: list) -> list:
    return [None if isinstance(v, float) and math.isnan(v) else v for v in values]


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.name)
@fixed(MAX_EXAMPLES)
@given(data=st.data())
def test_valid_files_read_back_as_written(fmt, data):
    table, records = data.draw(tables(fmt))
    with tempfile.TemporaryDirectory() as folder:
        back = fmt.read(write(Path(folder), fmt.name, table))
    columns = fmt.output(list(records[0]))
    assert list(back.columns) == columns
    for c in columns:
        assert plain(back[c].tolist()) == plain([r[c] for r in records]), c
        if fmt.kinds[c] == "int":
            assert back[c].dtype == np.int64


@pytest.mark.parametrize("case", CASES, ids=case_id)
@fixed(CASE_EXAMPLES)
@given(data=st.data())
def test_corrupted_files_raise_input_error_naming_file_and_line(case, data):
    fmt, what = case
    table, expect = data.draw(corrupted(fmt, what))
    with tempfile.TemporaryDirectory() as folder:
        path = write(Path(folder), fmt.name, table)
        with pytest.raises(InputError) as e:
            fmt.read(path)
    check_message(str(e.value), path, expect.line(table), expect)


# ----------------------------------------------------------------------------------------
# the encoder

#: Identifiers of subjects and trials in studies (commas and line breaks are quoted).
NAME = st.one_of(
    st.sampled_from(["1", "S01", "a,b", "a\nb", 'say "hi"']),
    st.text(string.ascii_letters + string.digits + " ,\n", min_size=1, max_size=4)
    .map(str.strip)
    .filter(bool),
)


@dataclass
class Study:
    """Raw tables as written (nan: a missing value) and how the layout is keyed."""

    trajectories: pd.DataFrame
    layout: pd.DataFrame
    per_subject: bool

    def keys(self) -> list[tuple[str, str]]:
        """(subject, trial) in file order."""
        traj = self.trajectories
        return list(dict.fromkeys(zip(traj["subject"], traj["trial"], strict=True)))

    def label(self, subject: str, trial: str) -> str:
        """How messages about the layout name a trial."""
        return f"subject {subject}, trial {trial}" if self.per_subject else f"trial {trial}"

    def write(self, folder: Path) -> tuple[Path, Path]:
        paths = folder / "trajectories.csv", folder / "layout.csv"
        self.trajectories.to_csv(paths[0], index=False)
        self.layout.to_csv(paths[1], index=False)
        return paths


@st.composite
def points(draw, low: float = -15.0, high: float = 15.0) -> tuple[float, float]:
    return draw(st.floats(low, high)), draw(st.floats(low, high))


@st.composite
def walks(draw, robust: bool) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 2) and headings (K,) of a wandering walk; ``robust``: K ≥ 8 samples at
    least 0.2 m apart."""
    k = draw(st.integers(8, 25) if robust else st.integers(1, 25))
    lengths = st.floats(0.2 if robust else 0.0, 0.4)
    steps = np.array(draw(st.lists(lengths, min_size=k - 1, max_size=k - 1)))
    turns = np.array(draw(st.lists(st.floats(-0.6, 0.6), min_size=k - 1, max_size=k - 1)))
    heading = draw(st.floats(-np.pi, np.pi)) + np.concatenate([[0.0], np.cumsum(turns)])
    start = np.array(draw(points(-5.0, 5.0)))
    moves = steps[:, None] * np.stack([np.cos(heading[1:]), np.sin(heading[1:])], axis=1)
    return start + np.concatenate([[[0.0, 0.0]], np.cumsum(moves, axis=0)]), heading


@st.composite
def layout_rows(draw, key: dict, with_radius: bool) -> list[dict]:
    """A walkway of 2 or 3 centre-line points, and a few targets and obstacles."""
    path = [np.array(draw(points(-5.0, 5.0)))]
    for _ in range(draw(st.integers(1, 2))):
        angle, length = draw(st.floats(-np.pi, np.pi)), draw(st.floats(0.5, 30.0))
        path.append(path[-1] + length * np.array([np.cos(angle), np.sin(angle)]))
    width = draw(st.floats(0.3, 5.0))
    rows = [{**key, "kind": "path", "x": x, "y": y, "width": width} for x, y in path]
    for kind in ("target", "obstacle"):
        for x, y in draw(st.lists(points(), max_size=3)):
            rows.append({**key, "kind": kind, "x": x, "y": y, "width": math.nan})
    if with_radius:
        for r in rows:
            r["radius"] = draw(maybe_missing(st.floats(0.05, 1.0)))
    return rows


@st.composite
def studies(draw, robust: bool = False) -> Study:
    """A raw study; ``robust``: long enough walks and at most two missing samples a trial,
    so that every trial encodes."""
    per_subject, with_t, with_heading, with_radius = (draw(st.booleans()) for _ in range(4))
    subjects = draw(st.lists(NAME, min_size=1, max_size=2, unique=True))
    trials = draw(st.lists(NAME, min_size=1, max_size=2, unique=True))
    keys = [{"subject": s, "trial": t} for s in subjects for t in trials]
    layout = []
    for key in keys if per_subject else [{"trial": t} for t in trials]:
        layout += draw(layout_rows(key, with_radius))
    samples = []
    for key in keys:
        xy, heading = draw(walks(robust))
        missing = draw(st.sets(st.integers(0, len(xy) - 1), max_size=2 if robust else len(xy)))
        for i in range(len(xy)):
            row = {**key, "x": xy[i, 0], "y": xy[i, 1]}
            if i in missing:
                row[draw(st.sampled_from(["x", "y"]))] = math.nan
            if with_heading:
                row["heading"] = draw(maybe_missing(st.just(heading[i])))
            samples.append(row)
    traj = pd.DataFrame(samples)
    if with_t:  # increasing times; the rows may then come in any order
        dt = draw(st.lists(st.floats(0.01, 0.1), min_size=len(traj), max_size=len(traj)))
        traj["t"] = np.cumsum(dt)
        traj = traj.iloc[draw(st.permutations(range(len(traj))))].reset_index(drop=True)
    return Study(traj, pd.DataFrame(layout), per_subject)


@dataclass
class Outcome:
    """What encoding one trial must give, by the documented rule."""

    subject: str
    trial: str
    steps: int | None = None  # None: the trial cannot be encoded
    dropped: int = 0
    reason: str = ""


def expected_outcomes(study: Study) -> list[Outcome]:
    """Per trial, in file order: samples with x and y, ordered by ``t``; then M − 1 steps
    with an initial heading, M − 2 without, of M = ⌊length / step + 0.01⌋ + 1 points."""
    out = []
    traj = study.trajectories
    for subject, trial in study.keys():
        g = traj[(traj["subject"] == subject) & (traj["trial"] == trial)]
        if "t" in g.columns:
            g = g.sort_values("t", kind="stable")
        ok = g["x"].notna() & g["y"].notna()
        o = Outcome(subject, trial, dropped=int((~ok).sum()))
        g = g[ok]
        if len(g) < 3:
            o.reason = "usable samples"
        else:
            xy = g[["x", "y"]].to_numpy()
            length = np.cumsum(np.hypot(*np.diff(xy, axis=0).T))[-1]
            h0 = "heading" in g.columns and np.isfinite(g["heading"].iloc[0])
            n = int(np.floor(length / CFG.step_length + 0.01)) - (0 if h0 else 1)
            o.steps, o.reason = (n, "") if n >= 1 else (None, "shorter than two model steps")
        out.append(o)
    return out


@pytest.mark.parametrize("robust", [False, True], ids=["any", "encodable"])
@fixed(ENCODER_EXAMPLES)
@given(data=st.data())
def test_encoding_follows_the_resampling_rule(robust, data):
    study = data.draw(studies(robust))
    outcomes = expected_outcomes(study)
    failing = [o for o in outcomes if o.steps is None]
    assert not (robust and failing)
    with tempfile.TemporaryDirectory() as folder:
        traj_path, layout_path = study.write(Path(folder))
        if failing:
            with pytest.raises(InputError) as e:
                encode_files(traj_path, layout_path)
            o = failing[0]  # trials are encoded in file order
            where = f"{traj_path}: subject {o.subject}, trial {o.trial}"
            assert str(e.value).startswith(where) and o.reason in str(e.value), e.value
            return
        steps, report = encode_files(traj_path, layout_path)
        if "t" in study.trajectories.columns:  # the same rows in time order encode the same
            in_order = replace(study, trajectories=study.trajectories.sort_values("t"))
            again, _ = encode_files(*in_order.write(Path(folder)))
            key = ["subject", "trial", "step"]
            pd.testing.assert_frame_equal(
                steps.sort_values(key, ignore_index=True), again.sort_values(key, ignore_index=True)
            )
    assert list(steps.columns) == [*io.STEP_ID_COLUMNS, *STATES]
    io.validate_steps(steps)  # states and actions in range, no step twice
    per_trial = steps.groupby(["subject", "trial"], sort=False)["step"]
    assert [(o.subject, o.trial, list(range(o.steps))) for o in outcomes] == [
        (s, t, g.tolist()) for (s, t), g in per_trial
    ]
    assert (report.n_trials, report.n_steps) == (len(outcomes), len(steps))
    assert report.dropped_samples == {
        (o.subject, o.trial): o.dropped for o in outcomes if o.dropped
    }


@fixed(ENCODER_EXAMPLES)
@given(
    angle=st.floats(-np.pi, np.pi),
    start=points(),
    spacing=st.floats(0.01, 0.5),
    length=st.floats(0.5, 30.0),
    walkway=layout_rows({"trial": "1"}, False),
)
def test_a_straight_walk_goes_straight(angle, start, spacing, length, walkway):
    s = np.arange(max(3, int(length / spacing) + 1)) * spacing
    x, y = start[0] + s * np.cos(angle), start[1] + s * np.sin(angle)
    traj = pd.DataFrame({"subject": "A", "trial": "1", "x": x, "y": y, "heading": angle})
    study = Study(traj, pd.DataFrame(walkway), per_subject=False)
    (outcome,) = expected_outcomes(study)
    with tempfile.TemporaryDirectory() as folder:
        steps, _ = encode_files(*study.write(Path(folder)))
    assert len(steps) == outcome.steps
    assert (steps["action"] == STRAIGHT).all()


UNENCODABLE = [
    "no layout",
    "one path row",
    "widths differ",
    "repeated point",
    "walkway too small",
    "walkway too large",
    "few samples",
    "standing still",
    "stray sample",
]


@st.composite
def unencodable(draw, what: str) -> tuple[Study, str, str, str]:
    """A study with one trial that cannot be encoded; the file and trial its error names
    and what it says."""
    study = draw(studies(robust=True))
    subject, trial = draw(st.sampled_from(study.keys()))
    lay, traj = study.layout.copy(), study.trajectories.copy()
    in_key = (lay["trial"] == trial).to_numpy()
    if study.per_subject:
        in_key = in_key & (lay["subject"] == subject).to_numpy()
    path_rows = lay.index[in_key & (lay["kind"] == "path").to_numpy()]
    samples = traj.index[((traj["subject"] == subject) & (traj["trial"] == trial)).to_numpy()]
    where, label = "layout", study.label(subject, trial)
    if what == "no layout":
        lay.loc[in_key, "trial"] = trial + "-other"  # a layout, but for another trial
        text = "no layout for"
    elif what == "one path row":
        lay, text = lay.drop(path_rows[1:]), "at least two 'path' rows"
    elif what == "widths differ":
        lay.loc[path_rows[-1], "width"] += draw(st.floats(0.01, 1.0))
        text = "different widths"
    elif what == "repeated point":
        i = lay.index.get_loc(draw(st.sampled_from(list(path_rows))))
        lay = pd.concat([lay.iloc[: i + 1], lay.iloc[i : i + 1], lay.iloc[i + 1 :]])
        text = "repeats a walkway centre-line point"
    elif what.startswith("walkway"):  # squared lengths underflow to 0 or overflow to inf
        small = what.endswith("small")
        size = 10.0 ** draw(st.integers(-320, -170) if small else st.integers(160, 300))
        lay = lay.drop(path_rows[2:])
        lay.loc[path_rows[:2], ["x", "y"]] = [[0.0, 0.0], [size, 0.0]]
        text = "too close together or too far apart"
    else:
        where, label = "trajectories", f"subject {subject}, trial {trial}"
        if what == "few samples":
            traj.loc[samples[2:], "x"] = math.nan
            text = "usable samples"
        elif what == "standing still":
            traj.loc[samples, ["x", "y"]] = [1.0, 2.0]
            text = "shorter than two model steps"
        else:
            usable = [i for i in samples if traj.loc[i, ["x", "y"]].notna().all()]
            stray = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.integers(7, 308))
            traj.loc[draw(st.sampled_from(usable)), "x"] = stray
            text = f"more than {MAX_STEPS} model steps"
    return Study(traj, lay, study.per_subject), where, label, text


@pytest.mark.parametrize("what", UNENCODABLE)
@fixed(CASE_EXAMPLES)
@given(data=st.data())
def test_unencodable_studies_name_the_file_and_trial(what, data):
    study, where, label, text = data.draw(unencodable(what))
    with tempfile.TemporaryDirectory() as folder:
        paths = dict(zip(["trajectories", "layout"], study.write(Path(folder)), strict=True))
        with pytest.raises(InputError) as e:
            encode_files(paths["trajectories"], paths["layout"])
    message = str(e.value)
    assert message.startswith(str(paths[where])), message
    assert label in message and text in message, (label, text, message)


# ----------------------------------------------------------------------------------------
# the command line


def run_cli(argv: list) -> tuple[int, str, str]:
    """Exit status, stdout and stderr of the CLI; warnings it would print count as stderr."""
    out, err = _io.StringIO(), _io.StringIO()
    with (
        warnings.catch_warnings(record=True) as caught,
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.simplefilter("default")
        code = main([str(a) for a in argv])
    shown = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    return code, out.getvalue(), err.getvalue() + "".join(f"{w.message}\n" for w in shown)


def assert_one_line_error(code: int, out: str, err: str, path: Path) -> None:
    assert code == 2, (code, out, err)
    assert out == ""
    assert err.startswith("bayes-modirl: error: ") and err.count("\n") == 1, err
    assert err.endswith("\n") and "Traceback" not in err
    assert str(path) in err


@pytest.mark.parametrize("what", STEPS.corruptions)
@fixed(CLI_EXAMPLES)
@given(data=st.data())
def test_cli_fit_rejects_bad_steps_in_one_line(what, data):
    table, _ = data.draw(corrupted(STEPS, what))
    with tempfile.TemporaryDirectory() as folder:
        path = write(Path(folder), "steps.csv", table)
        out = Path(folder) / "fit"
        result = run_cli(["fit", path, "--method", "mle", "--eta", "30", "--out", out])
        assert_one_line_error(*result, path)
        assert not out.exists()


#: Valid files to pair with a bad one of the other kind (the reader fails first).
GOOD_LAYOUT = b"trial,kind,x,y,width\n1,path,0,0,1.5\n1,path,20,0,1.5\n"
GOOD_TRAJECTORIES = b"subject,trial,x,y\n" + b"".join(b"A,1,%d,0\n" % i for i in range(20))
ENCODE_CASES = [("trajectories", w) for w in TRAJECTORIES.corruptions]
ENCODE_CASES += [("layout", w) for w in LAYOUT.corruptions]
ENCODE_CASES += [("study", w) for w in UNENCODABLE]


@st.composite
def bad_encode_inputs(draw, which: str, what: str) -> tuple[bytes, bytes, str]:
    """Trajectory and layout files, one of them bad, and which."""
    if which == "trajectories":
        table, _ = draw(corrupted(TRAJECTORIES, what))
        return render(table)[0], GOOD_LAYOUT, which
    if which == "layout":
        table, _ = draw(corrupted(LAYOUT, what))
        return GOOD_TRAJECTORIES, render(table)[0], which
    study, where, _, _ = draw(unencodable(what))
    with tempfile.TemporaryDirectory() as folder:
        paths = study.write(Path(folder))
        return paths[0].read_bytes(), paths[1].read_bytes(), where


@pytest.mark.parametrize("case", ENCODE_CASES, ids=lambda c: f"{c[0]}-{c[1]}".replace(" ", "-"))
@fixed(CLI_EXAMPLES)
@given(data=st.data(), existing=st.booleans())
def test_cli_encode_rejects_bad_inputs_and_writes_nothing(case, data, existing):
    traj, layout, bad = data.draw(bad_encode_inputs(*case))
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        (folder / "trajectories.csv").write_bytes(traj)
        (folder / "layout.csv").write_bytes(layout)
        out = folder / "steps.csv"
        if existing:
            out.write_text("left as it was\n")
        before = sorted(folder.iterdir())
        argv = ["encode", folder / "trajectories.csv", folder / "layout.csv", "--out", out]
        assert_one_line_error(*run_cli(argv), folder / f"{bad}.csv")
        assert sorted(folder.iterdir()) == before  # no output, no temporary file left
        if existing:
            assert out.read_text() == "left as it was\n"


@fixed(ENCODER_EXAMPLES)
@given(study=studies(robust=True))
def test_cli_encode_writes_what_the_encoder_returns(study):
    with tempfile.TemporaryDirectory() as name:
        traj_path, layout_path = study.write(Path(name))
        out = Path(name) / "out" / "steps.csv"
        code, stdout, stderr = run_cli(["encode", traj_path, layout_path, "--out", out])
        assert (code, stdout) == (0, f"{out}\n"), stderr
        steps, report = encode_files(traj_path, layout_path)
        assert stderr == f"{report}\n"
        pd.testing.assert_frame_equal(io.read_steps(out), steps, check_dtype=False)


# ----------------------------------------------------------------------------------------
# regressions: failing examples the properties found, kept as explicit tests

STEPS_HEADER = "subject,trial,step,action,s_target,s_obstacle,s_walkway\n"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        # integers beyond 2**53 were wrapped to -2**63 (silently, in the step column)
        (
            STEPS_HEADER + "S1,1,99999999999999999999,2,5,5,60\n",
            r"steps.csv, line 2, column 'step': expected an integer of at most 15 digits, "
            r"got '99999999999999999999'",
        ),
        (STEPS_HEADER + "S1,1,0,1e300,5,5,60\n", r"line 2, column 'action': expected an integer"),
        # ... or rounded, so that two different steps were reported as one appearing twice
        (
            STEPS_HEADER + "S1,1,9007199254740992,2,5,5,60\nS1,1,9007199254740993,2,5,5,60\n",
            r"line 2, column 'step': expected an integer of at most 15 digits",
        ),
        # blank lines and quoted line breaks shifted the line numbers
        (
            STEPS_HEADER + "S1,1,0,2,5,5,60\n\nS1,1,1,9,5,5,60\n",
            r"steps.csv, line 4, column 'action': 9 is out of range 0..4",
        ),
        (
            "\n" + STEPS_HEADER + '"S\n1",1,0,2,5,5,60\nS1,1,1,x,5,5,60\n',
            r"steps.csv, line 5, column 'action': expected an integer, got 'x'",
        ),
        (
            STEPS_HEADER + '"S\n1",1,0,2,5,5,60\nS1,1,1,2,5,5,60,7\n',
            r"steps.csv, line 4: 8 fields, but the header has 7",
        ),
        # a repeated column was renamed 'step.1' and ignored
        (
            STEPS_HEADER.replace("\n", ",step\n") + "S1,1,0,2,5,5,60,3\n",
            r"steps.csv, line 1: column 'step' appears more than once",
        ),
    ],
)
def test_regression_steps_files(tmp_path, text, pattern):
    path = tmp_path / "steps.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=pattern):
        io.read_steps(path)


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        # one field too many on the first row made the first column an index: every value
        # moved one column to the left (subject '1', trial '0.5', x 0.7, y 9)
        (
            b"subject,trial,x,y\nS1,1,0.5,0.7,9\nS1,1,0.6,0.7\n",
            r"trajectories.csv, line 2: 5 fields, but the header has 4",
        ),
        # a column that differs from another only by spaces raised AttributeError
        (b"subject,trial,x,y,x \nS1,1,0.5,0.7,9\n", r"line 1: column 'x' appears more than once"),
        # bytes that are not UTF-8 were reported without their line
        (
            b"subject,trial,x,y\nS1,1,0.5,0.7\nS\xff1,1,0.6,0.7\n",
            r"trajectories.csv, line 3: not UTF-8 text \(byte 0xff\)",
        ),
    ],
)
def test_regression_trajectory_files(tmp_path, data, pattern):
    path = tmp_path / "trajectories.csv"
    path.write_bytes(data)
    with pytest.raises(InputError, match=pattern):
        io.read_trajectories(path)


ONE_TRIAL_LAYOUT = pd.DataFrame(
    {
        "trial": ["1"] * 3,
        "kind": ["path", "path", "target"],
        "x": [0.0, 20.0, 10.0],
        "y": [0.0, 0.0, 0.5],
        "width": [1.5, 1.5, math.nan],
    }
)


def _encode(tmp_path, x, y, layout=ONE_TRIAL_LAYOUT):
    traj = pd.DataFrame({"subject": "A", "trial": "1", "x": x, "y": y})
    return encode_files(*Study(traj, layout, per_subject=False).write(tmp_path))


@pytest.mark.parametrize(
    ("x", "pattern"),
    [
        # too short to give one step, with a target: ValueError (argmax of an empty sequence)
        (np.zeros(30), r" is shorter than two model steps"),
        (np.arange(30) * 1e-300, r" is shorter than two model steps"),
        # a stray sample: MemoryError, ValueError, OverflowError; 1e6 m: 7.5 million steps
        (np.r_[np.arange(30) * 0.133, 1e6], r": the path is 1e\+06 m long, more than 1000000"),
        (np.r_[np.arange(30) * 0.133, 1e12], r": the path is 1e\+12 m long"),
        (np.r_[np.arange(30) * 0.133, 1e300], r": the path is 1e\+300 m long"),
        (np.r_[np.arange(30) * 0.133, 1e308, -1e308], r": the path is inf m long"),
    ],
)
def test_regression_unencodable_trajectories(tmp_path, x, pattern):
    with pytest.raises(InputError, match=r"trajectories.csv: subject A, trial 1" + pattern):
        _encode(tmp_path, x, np.zeros(len(x)))


@pytest.mark.parametrize("end", [1e-300, 1e200])
def test_regression_walkway_too_small_or_large_to_measure(tmp_path, end):
    # squared segment lengths of 0 or inf gave NaN distances, encoded as valid-looking states
    layout = ONE_TRIAL_LAYOUT.assign(x=[0.0, end, 10.0])
    with pytest.raises(InputError, match=r"layout.csv: trial 1 has walkway centre-line points"):
        _encode(tmp_path, np.arange(30) * 0.133, np.zeros(30), layout)


def test_regression_cli_output_path_that_cannot_be_written(tmp_path):
    traj, lay = Study(
        pd.DataFrame({"subject": "A", "trial": "1", "x": np.arange(30) * 0.133, "y": 0.0}),
        ONE_TRIAL_LAYOUT,
        per_subject=False,
    ).write(tmp_path)
    # --out naming a folder, or inside a file: IsADirectoryError, FileExistsError tracebacks
    for out, message in [(tmp_path, "is a folder"), (traj / "steps.csv", "File exists")]:
        code, stdout, stderr = run_cli(["encode", traj, lay, "--out", out])
        assert (code, stdout) == (2, "")
        assert stderr.count("\n") == 1 and message in stderr, stderr


def test_regression_cli_error_naming_a_trial_with_a_line_break(tmp_path):
    # the message quoted the trial as written, and so took two lines
    traj = pd.DataFrame({"subject": "A", "trial": "t\n1", "x": [0.0, 0.1], "y": 0.0})
    layout = ONE_TRIAL_LAYOUT.assign(trial="t\n1")
    paths = Study(traj, layout, per_subject=False).write(tmp_path)
    code, _, stderr = run_cli(["encode", *paths, "--out", tmp_path / "steps.csv"])
    assert code == 2
    assert stderr == (
        f"bayes-modirl: error: {paths[0]}: subject A, trial t\\n1 has 2 usable samples; "
        "at least 3 are needed\n"
    )
