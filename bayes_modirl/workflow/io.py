"""Reading and writing the package's CSV formats, validated once at the boundary.

Formats (DESIGN.md §4):

* ``steps.csv``: ``subject, trial, step, action, s_<module>...`` — integer actions and module
  state indices (the model's input and the export format).
* ``trajectories.csv``: ``subject, trial, x, y`` and optional ``t``, ``heading``.
* ``layout.csv``: ``trial`` (optional ``subject``), ``kind`` (``path`` or a kind the world's
  modules look at: ``target`` and ``obstacle`` in the default world), ``x, y``, optional
  ``radius``; ``path`` rows are the walkway centre line in order and carry ``width``. A row
  with ``x2, y2`` is a wall from (x, y) to (x2, y2); a row with ``t`` and ``id`` is a sample
  of a moving object's track (optional ``group``: who it walks with); a row with an empty
  ``subject`` belongs to every subject's layout of its trial.
* Q-tables: long CSV ``module, state, action, q``.

Every problem raises :class:`~bayes_modirl.errors.InputError` naming the file, the line (as
an editor shows it, the header being line 1) or the column, and what was expected.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import atomic_write
from bayes_modirl.world.config import MODULES, WorldConfig
from bayes_modirl.world.modules import Module
from bayes_modirl.world.qtables import QTables, load_qtables

STEP_ID_COLUMNS = ("subject", "trial", "step", "action")
#: Layout kinds of the default world (``path`` rows are the walkway).
LAYOUT_KINDS = ("target", "obstacle", "path")
#: Cell values read as a missing number where missing values are allowed.
MISSING_TOKENS = ("", "nan", "na", "null")


def state_columns(modules: Sequence[str] | Sequence[Module] = MODULES) -> list[str]:
    """Names of the state columns of ``steps.csv``: ``s_<module>`` (names or modules)."""
    return [f"s_{getattr(m, 'name', m)}" for m in modules]


# ----------------------------------------------------------------------------------------
# generic validation


#: Files larger than this many bytes are read in chunks by the encoder by default.
CHUNK_BYTES = 64 * 2**20
#: Rows per chunk of a chunked read.
CHUNK_ROWS = 200_000


def read_csv(path: Path | str, what: str) -> pd.DataFrame:
    """Read a CSV with every cell as text (validation converts), or raise an InputError.

    The header is read as a row of its own, so that a repeated column name is an error (not
    renamed to ``name.1``) and a first row with one field too many is an error (not taken
    as an index). Blank lines are skipped; messages give the line an editor shows.
    """
    chunks = list(read_csv_chunks(path, what, None))
    return chunks[0]


def read_csv_chunks(
    path: Path | str, what: str, chunk_rows: int | None = CHUNK_ROWS
) -> Iterator[pd.DataFrame]:
    """Read a CSV as :func:`read_csv` does, ``chunk_rows`` data rows at a time.

    Every chunk has the file's column names, text cells, the ``source`` attribute and index
    labels that continue from chunk to chunk (label ``i`` is the ``i``-th data record), so
    messages from the validators name the right line. Memory stays at one chunk.

    Parameters
    ----------
    path
        The CSV file.
    what
        What the file is (``"trajectories"``, ...), for messages.
    chunk_rows
        Data rows per chunk; ``None`` reads the whole file as one chunk.

    Yields
    ------
    pandas.DataFrame
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    names: list[str] | None = None
    rows = 0
    with _csv_errors(path, what):
        raw_chunks = pd.read_csv(
            path,
            header=None,
            dtype=str,
            keep_default_na=False,
            skipinitialspace=True,
            chunksize=chunk_rows,  # the first chunk holds the header and one row fewer
        )
        for raw in [raw_chunks] if chunk_rows is None else raw_chunks:
            if names is None:
                names = _header(path, raw.iloc[0])
                raw = raw.iloc[1:]
            df = raw.set_axis(raw.index - 1)
            if df.shape[1] != len(names):  # defensive: pandas keeps the first chunk's width
                raise InputError(f"{path}: rows have {df.shape[1]} fields, the header {len(names)}")
            df.columns = names
            df.attrs["source"] = str(path)
            rows += len(df)
            if len(df):
                yield df
    if rows == 0:
        raise InputError(f"{path}: {what} file has a header but no rows")


def _header(path: Path, first: pd.Series) -> list[str]:
    """Column names from the header record; a repeated name is an error."""
    names = [str(c).strip() for c in first]
    names = [c or f"Unnamed: {i}" for i, c in enumerate(names)]
    seen: set[str] = set()
    for c in names:
        if c in seen:
            raise InputError(
                f"{path}, line {_file_line(path, 0)}: column {c!r} appears more than once"
            )
        seen.add(c)
    return names


@contextmanager
def _csv_errors(path: Path, what: str) -> Iterator[None]:
    """Turn pandas' parsing errors into one InputError naming the file and line."""
    try:
        yield
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: {what} file is empty (expected a header row)") from None
    except UnicodeDecodeError:
        line, byte = _undecodable_line(path)
        raise InputError(
            f"{path}, line {line}: not UTF-8 text (byte 0x{byte:02x}); save the file as UTF-8"
        ) from None
    except pd.errors.ParserError as e:
        msg = str(e).strip().splitlines()[-1]
        m = re.search(r"Expected (\d+) fields in line \d+, saw (\d+)", msg)
        if m:
            line = next((n for n, row in _records(path) if len(row) > int(m[1])), None)
            if line is not None:
                raise InputError(
                    f"{path}, line {line}: {m[2]} fields, but the header has {m[1]}"
                ) from None
        raise InputError(f"{path}: not a readable CSV file ({msg})") from None


def _records(path: Path | str) -> Iterator[tuple[int, list[str]]]:
    """The non-blank CSV records of a file with the line each starts on (header first).

    Parses as :func:`read_csv` does; used only to place an error, so it is read again
    only when there is one.
    """
    with open(path, encoding="utf-8-sig", errors="replace", newline="") as f:
        reader = csv.reader(f, skipinitialspace=True)
        start = 1
        try:
            for row in reader:
                if len(row) > 1 or any(c.strip() for c in row):
                    yield start, row
                start = reader.line_num + 1
        except csv.Error:
            return


def _file_line(path: Path | str, record: int) -> int:
    """Line on which CSV record ``record`` (0 = header) starts."""
    for k, (line, _) in enumerate(_records(path)):
        if k == record:
            return line
    return record + 1


def _undecodable_line(path: Path | str) -> tuple[int, int]:
    """Line and value of the first byte that is not UTF-8."""
    with open(path, "rb") as f:
        for n, line in enumerate(f, 1):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError as e:
                return n, line[e.start]
    return 1, 0


def require_columns(df: pd.DataFrame, path: Path | str, columns: Sequence[str]) -> None:
    """Raise if any required column is missing."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(repr(c) for c in missing)} (found: {', '.join(df.columns)})"
        )


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _line(df: pd.DataFrame, i: int) -> int:
    """Editor line of row ``i`` of ``df`` (the header is line 1, blank lines count).

    A table from :func:`read_csv` knows its file, and its index labels are its rows there.
    """
    source = df.attrs.get("source")
    if source is None:
        return i + 2
    return _file_line(source, int(df.index[i]) + 1)


def text_column(df: pd.DataFrame, path: Path | str, col: str) -> pd.Series:
    """A non-empty text column (identifiers such as subject and trial)."""
    s = df[col].astype(str).str.strip()
    bad = (s == "").to_numpy()
    if bad.any():
        i = _first_bad(bad)
        raise InputError(f"{path}, line {_line(df, i)}, column {col!r}: empty value")
    return s


def numeric_column(
    df: pd.DataFrame,
    path: Path | str,
    col: str,
    *,
    integer: bool = False,
    allow_empty: bool = False,
) -> np.ndarray:
    """A column converted to float (or int), with the first bad cell reported.

    With ``allow_empty``, empty cells (and ``nan``, ``na``, ``null``) become ``nan``
    (floats only).
    """
    raw = df[col].astype(str).str.strip()
    num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    if allow_empty:
        empty = raw.str.lower().isin(MISSING_TOKENS).to_numpy()
    else:
        empty = np.zeros(len(raw), bool)
    bad = ~np.isfinite(num) & ~empty
    kind = "an integer" if integer else "a number"
    if bad.any():
        i = _first_bad(bad)
        raise InputError(
            f"{path}, line {_line(df, i)}, column {col!r}: expected {kind}, got {raw.iloc[i]!r}"
        )
    if integer:
        # beyond 2**53 a float no longer holds every integer (nor does int64 beyond 2**63)
        frac = (num != np.round(num)) | (np.abs(num) >= 2.0**53)
        if frac.any():
            i = _first_bad(frac)
            raise InputError(
                f"{path}, line {_line(df, i)}, column {col!r}: expected an integer"
                f"{' of at most 15 digits' if np.abs(num[i]) >= 2.0**53 else ''}, "
                f"got {raw.iloc[i]!r}"
            )
        return num.astype(np.int64)
    return np.where(empty, np.nan, num)


def integer_in_range(
    df: pd.DataFrame, path: Path | str, col: str, low: int, high: int
) -> np.ndarray:
    """An integer column whose values lie in ``[low, high]``."""
    v = numeric_column(df, path, col, integer=True)
    bad = (v < low) | (v > high)
    if bad.any():
        i = _first_bad(bad)
        raise InputError(
            f"{path}, line {_line(df, i)}, column {col!r}: {v[i]} is out of range {low}..{high}"
        )
    return v


# ----------------------------------------------------------------------------------------
# steps.csv


def validate_steps(
    df: pd.DataFrame,
    path: Path | str = "steps",
    *,
    modules: Sequence[str] = MODULES,
    n_states: int | Sequence[int] = 121,
    n_actions: int = 5,
) -> pd.DataFrame:
    """Validate and normalise an encoded-steps table.

    Parameters
    ----------
    df
        The table (cells may be text, as read from CSV).
    path
        Name used in messages.
    modules
        Module names; one ``s_<module>`` column each.
    n_states, n_actions
        Valid state indices are ``0..n_states-1`` (one number for all modules, or one per
        module), actions ``0..n_actions-1``.

    Returns
    -------
    pandas.DataFrame
        Columns ``subject`` and ``trial`` as text, the others as int64, rows in file order;
        an optional ``group`` column (text) is kept.
    """
    out = _step_rows(df, path, modules, n_states, n_actions)
    _check_step_table(out, df, path)
    return out


def _step_rows(
    df: pd.DataFrame,
    path: Path | str,
    modules: Sequence[str],
    n_states: int | Sequence[int],
    n_actions: int,
) -> pd.DataFrame:
    """The checks of :func:`validate_steps` that look at one row at a time."""
    cols = [*STEP_ID_COLUMNS, *state_columns(modules)]
    require_columns(df, path, cols)
    extra = [c for c in df.columns if str(c).startswith("s_") and c not in cols]
    if extra:
        raise InputError(
            f"{path}: column {extra[0]!r} is the state of a module that the world or Q-tables "
            f"used here do not have (modules: {', '.join(modules)}); fit with those the steps "
            "were encoded for (--world, --qtables)"
        )
    out = pd.DataFrame(
        {
            "subject": text_column(df, path, "subject").to_numpy(),
            "trial": text_column(df, path, "trial").to_numpy(),
            "step": numeric_column(df, path, "step", integer=True),
            "action": integer_in_range(df, path, "action", 0, n_actions - 1),
        }
    )
    sizes = [n_states] * len(modules) if np.ndim(n_states) == 0 else list(n_states)
    for c, size in zip(state_columns(modules), sizes, strict=True):
        out[c] = integer_in_range(df, path, c, 0, int(size) - 1)
    if "group" in df.columns:
        out["group"] = text_column(df, path, "group").to_numpy()
    return out


def _check_step_table(out: pd.DataFrame, lines: pd.DataFrame, path: Path | str) -> None:
    """The checks of :func:`validate_steps` across rows; ``lines`` places row i in the file."""
    if "group" in out.columns:
        per_subject = out.groupby("subject")["group"].nunique()
        if (per_subject > 1).any():
            raise InputError(
                f"{path}, column 'group': subject {per_subject[per_subject > 1].index[0]!r} "
                "is in more than one group"
            )
    dup = out.duplicated(["subject", "trial", "step"]).to_numpy()
    if dup.any():
        i = _first_bad(dup)
        raise InputError(
            f"{path}, line {_line(lines, i)}: step {out['step'].iloc[i]} of subject "
            f"{out['subject'].iloc[i]!r}, trial {out['trial'].iloc[i]!r} appears twice"
        )


def _shared_text(values: pd.Series) -> pd.Series:
    """The same text column holding one object per distinct value (8 bytes a row)."""
    return pd.Series(pd.Categorical(values)).astype(str)


def read_steps(
    path: Path | str, qtables: QTables | None = None, *, chunk_rows: int | None = None
) -> pd.DataFrame:
    """Read and validate ``steps.csv``.

    Parameters
    ----------
    path
        The file.
    qtables
        Q-tables whose module names and sizes define the valid columns and ranges (default:
        the default world's; they may come from any world or from a Q-table CSV).
    chunk_rows
        Rows parsed at a time: ``0`` parses the whole file at once, ``None`` (default) files
        above :data:`CHUNK_BYTES` in chunks of :data:`CHUNK_ROWS`. Parsing in chunks keeps
        the text of one chunk in memory, not of the file; the table is the same.

    Returns
    -------
    pandas.DataFrame
        See :func:`validate_steps`.
    """
    qtables = qtables if qtables is not None else load_qtables(WorldConfig())
    sizes = (qtables.modules, qtables.n_states, qtables.n_actions)
    path = Path(path)
    if chunk_rows is None:
        chunk_rows = CHUNK_ROWS if path.is_file() and path.stat().st_size > CHUNK_BYTES else 0
    if chunk_rows < 0:
        raise InputError(f"chunk_rows must be 0 (read whole) or positive, got {chunk_rows}")
    if chunk_rows == 0:
        return validate_steps(
            read_csv(path, "steps"), path, modules=sizes[0], n_states=sizes[1], n_actions=sizes[2]
        )
    parts, labels = [], []
    for chunk in read_csv_chunks(path, "steps", chunk_rows):
        part = _step_rows(chunk, path, *sizes)
        for c in ("subject", "trial", "group"):
            if c in part.columns:
                part[c] = _shared_text(part[c])
        parts.append(part)
        labels.append(chunk.index.to_numpy())
    out = pd.concat(parts, ignore_index=True)
    lines = pd.DataFrame(index=np.concatenate(labels))
    lines.attrs["source"] = str(path)
    _check_step_table(out, lines, path)
    return out


def write_steps(df: pd.DataFrame, path: Path | str, world: WorldConfig | None = None) -> Path:
    """Atomically write an encoded-steps table (columns in the canonical order).

    With ``world``, the world the steps were encoded in is recorded beside them
    (:func:`write_steps_world`).
    """
    states = [c for c in df.columns if c.startswith("s_")]
    cols = [*STEP_ID_COLUMNS, *states, *(["group"] if "group" in df.columns else [])]
    out = atomic_write(path, lambda p: df[cols].to_csv(p, index=False))
    if world is not None:
        write_steps_world(path, world)
    return out


def world_sidecar(steps: Path | str) -> Path:
    """The file beside a ``steps.csv`` that records its world: ``steps.world.toml``."""
    steps = Path(steps)
    return steps.with_name(steps.stem + ".world.toml")


def write_steps_world(steps: Path | str, world: WorldConfig) -> Path:
    """Record the world a ``steps.csv`` was encoded in, as a world file beside it.

    :func:`steps_world` reads it back, and :func:`~bayes_modirl.workflow.fit.fit` uses it
    (or refuses a fit under another world), so steps are never fitted silently with another
    world's Q-tables.
    """
    from bayes_modirl.world.worldfile import world_toml

    text = world_toml(world)
    return atomic_write(world_sidecar(steps), lambda p: p.write_text(text))


def steps_world(steps: Path | str) -> WorldConfig | None:
    """The world recorded beside a ``steps.csv``, or ``None`` if none is recorded."""
    from bayes_modirl.world.worldfile import read_world

    side = world_sidecar(steps)
    return read_world(side) if side.is_file() else None


def steps_arrays(steps: pd.DataFrame, qtables: QTables) -> tuple[np.ndarray, np.ndarray]:
    """Feature tensor and actions of a validated steps table.

    Returns
    -------
    F : numpy.ndarray
        Shape (T, N, A): ``F[t, n, a] = Q₁⁽ⁿ⁾(s_t⁽ⁿ⁾, a)``.
    actions : numpy.ndarray
        Shape (T,) int.
    """
    s = steps[state_columns(qtables.modules)].to_numpy(dtype=np.int64)
    return qtables.features(s), steps["action"].to_numpy(dtype=np.int64)


# ----------------------------------------------------------------------------------------
# Q-tables


def qtables_frame(qtables: QTables) -> pd.DataFrame:
    """Long table ``module, state, action, q`` (N × S × A rows)."""
    n, s, a = qtables.shape
    mi, si, ai = np.meshgrid(np.arange(n), np.arange(s), np.arange(a), indexing="ij")
    return pd.DataFrame(
        {
            "module": np.asarray(qtables.modules)[mi.ravel()],
            "state": si.ravel(),
            "action": ai.ravel(),
            "q": qtables.values.ravel(),
        }
    )


def write_qtables_csv(qtables: QTables, path: Path | str) -> Path:
    """Atomically write the long-format Q-table CSV (each module's own states only)."""
    df = qtables_frame(qtables)
    size = dict(zip(qtables.modules, qtables.n_states, strict=True))
    df = df[df["state"] < df["module"].map(size)]
    return atomic_write(path, lambda p: df.to_csv(p, index=False, float_format="%.10g"))


def read_qtables_csv(path: Path | str) -> QTables:
    """Read unit Q-tables of any task from the long CSV ``module, state, action, q``.

    Modules appear in the order of their first row; each module's states are ``0..S_n-1``
    and every module has the same actions ``0..A-1``; every (module, state, action) must
    appear exactly once. The tables then fit any ``steps.csv`` whose ``s_<module>``
    columns index them (:func:`read_steps`), whatever the task.

    Returns
    -------
    QTables
        ``values`` of shape (N, S, A), zero-padded to the largest module; ``config`` None.
    """
    df = read_csv(path, "Q-table")
    require_columns(df, path, ["module", "state", "action", "q"])
    module = text_column(df, path, "module").to_numpy()
    state = numeric_column(df, path, "state", integer=True)
    action = numeric_column(df, path, "action", integer=True)
    q = numeric_column(df, path, "q")
    for name, v in (("state", state), ("action", action)):
        bad = v < 0
        if bad.any():
            i = _first_bad(bad)
            raise InputError(f"{path}, line {_line(df, i)}, column {name!r}: must be 0 or more")
    names = list(dict.fromkeys(module))
    n_actions = int(action.max()) + 1
    sizes = []
    index = {m: i for i, m in enumerate(names)}
    mi = np.array([index[m] for m in module])
    for i, m in enumerate(names):
        sel = mi == i
        sizes.append(int(state[sel].max()) + 1)
        expected = sizes[-1] * n_actions
        if sel.sum() != expected:
            raise InputError(
                f"{path}: module {m!r} has {int(sel.sum())} rows; states 0..{sizes[-1] - 1} × "
                f"actions 0..{n_actions - 1} need {expected}, each once"
            )
    dup = pd.DataFrame({"m": mi, "s": state, "a": action}).duplicated().to_numpy()
    if dup.any():
        i = _first_bad(dup)
        raise InputError(
            f"{path}, line {_line(df, i)}: module {module[i]!r}, state {state[i]}, "
            f"action {action[i]} appears twice"
        )
    values = np.zeros((len(names), max(sizes), n_actions))
    values[mi, state, action] = q
    return QTables(
        values, None, solver=f"file {Path(path).name}", names=tuple(names), sizes=tuple(sizes)
    )


# ----------------------------------------------------------------------------------------
# trajectories.csv and layout.csv


def validate_trajectories(df: pd.DataFrame, path: Path | str = "trajectories") -> pd.DataFrame:
    """Validate raw trajectories: ``subject, trial, x, y`` and optional ``t``, ``heading``.

    Missing positions (empty, ``nan``, ``NA``) are kept as ``nan`` (the encoder drops and
    counts them); any other non-numeric value is an error.
    """
    require_columns(df, path, ["subject", "trial", "x", "y"])
    out = pd.DataFrame(
        {
            "subject": text_column(df, path, "subject").to_numpy(),
            "trial": text_column(df, path, "trial").to_numpy(),
        }
    )
    for c in ("x", "y", "t", "heading"):
        if c in df.columns:
            out[c] = numeric_column(df, path, c, allow_empty=True)
    return out


def validate_layout(
    df: pd.DataFrame, path: Path | str = "layout", kinds: Sequence[str] | None = None
) -> pd.DataFrame:
    """Validate a layout table; ``path`` rows must carry a positive ``width``.

    Parameters
    ----------
    df
        The table (cells may be text).
    path
        Name used in messages.
    kinds
        Object kinds allowed besides ``path`` (default: the default world's, target and
        obstacle); a world's are :attr:`WorldConfig.object_kinds`.
    """
    require_columns(df, path, ["trial", "kind", "x", "y"])
    allowed = (*(LAYOUT_KINDS[:-1] if kinds is None else kinds), "path")
    lower = df["kind"].astype(str).str.strip().str.lower()
    known = {k.lower(): k for k in allowed}
    kind_col = lower.map(known)
    bad = kind_col.isna().to_numpy()
    if bad.any():
        i = _first_bad(bad)
        raise InputError(
            f"{path}, line {_line(df, i)}, column 'kind': unknown object kind "
            f"{df['kind'].iloc[i]!r} (expected one of {', '.join(allowed)})"
        )
    out = pd.DataFrame(
        {"trial": text_column(df, path, "trial").to_numpy(), "kind": kind_col.to_numpy()}
    )
    if "subject" in df.columns:
        # an empty subject: a row of every subject's layout of that trial
        subject = df["subject"].astype(str).str.strip()
        out.insert(0, "subject", subject.mask(subject.str.lower().isin(MISSING_TOKENS), ""))
    out["x"] = numeric_column(df, path, "x")
    out["y"] = numeric_column(df, path, "y")
    is_path = (out["kind"] == "path").to_numpy()
    for c in ("radius", "width", *MOVING_COLUMNS[:3]):
        if c in df.columns:
            out[c] = numeric_column(df, path, c, allow_empty=True)
    for c in MOVING_COLUMNS[3:]:
        if c in df.columns:
            text = df[c].astype(str).str.strip()
            out[c] = text.mask(text.str.lower().isin(MISSING_TOKENS), "").to_numpy()
    _check_forms(out, df, path, is_path)
    if is_path.any():
        if "width" not in out.columns:
            raise InputError(f"{path}: 'path' rows need a 'width' column (walkway width in metres)")
        w = out["width"].to_numpy()
        bad = is_path & ~(w > 0)
        if bad.any():
            i = _first_bad(bad)
            raise InputError(
                f"{path}, line {_line(df, i)}, column 'width': path rows need a positive width"
            )
    return out


#: Optional ``layout.csv`` columns of the objects that are not points standing still: a
#: wall's other end (``x2``, ``y2``), a moving object's sample time (``t``), its name
#: (``id``) and who it walks with (``group``).
MOVING_COLUMNS = ("x2", "y2", "t", "id", "group")


def _check_forms(
    out: pd.DataFrame, df: pd.DataFrame, path: Path | str, is_path: np.ndarray
) -> None:
    """Each layout row is one form: a point, a segment (``x2``, ``y2``) or a moving object's
    sample (``t`` and ``id``); raise naming the first row that is none or two."""
    n = len(out)
    none = np.zeros(n, bool)
    has = {c: (~np.isnan(out[c].to_numpy())) if c in out else none for c in MOVING_COLUMNS[:3]}
    ident = (out["id"].to_numpy() != "") if "id" in out else none
    segment = has["x2"] | has["y2"]
    moving = has["t"]
    problems = [
        (segment & ~(has["x2"] & has["y2"]), "x2", "a wall needs both ends: x2 and y2"),
        (segment & moving, "t", "a row is a wall (x2, y2) or a moving object's sample, not both"),
        (moving & ~ident, "id", "a moving object's sample (a time t) needs the object's id"),
        ((segment | moving) & is_path, "kind", "'path' rows are walkway points, not walls"),
    ]  # fmt: skip
    for bad, col, text in problems:
        if bad.any():
            i = _first_bad(bad)
            raise InputError(f"{path}, line {_line(df, i)}, column {col!r}: {text}")


def read_trajectories(path: Path | str) -> pd.DataFrame:
    """Read and validate ``trajectories.csv``."""
    return validate_trajectories(read_csv(path, "trajectories"), path)


def read_layout(path: Path | str, kinds: Sequence[str] | None = None) -> pd.DataFrame:
    """Read and validate ``layout.csv`` (``kinds`` as in ``validate_layout``)."""
    return validate_layout(read_csv(path, "layout"), path, kinds)
