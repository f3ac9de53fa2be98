"""The notebooks in ``notebooks/``: they run end to end at small sizes and use the public API.

Each notebook is executed with ``BAYES_MODIRL_QUICK=1`` in a fresh kernel of this
interpreter, in an empty temporary folder (the example study comes from the package,
``bm.EXAMPLE_DIR``), so the stored notebooks and their outputs are never touched.
"""

import ast
import re
from pathlib import Path

import pytest

import bayes_modirl as bm

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXPECTED = [
    "01_quickstart",
    "02_fit_your_csv",
    "03_gridwalk_vs_nuts",
    "04_reproduce_the_paper",
    "05_predict_new_layouts",
    "06_your_own_world",
    "07_discount_factors",
    "08_real_recordings",
    "09_crowds",
]


def _code(nb) -> list[str]:
    return [c.source for c in nb.cells if c.cell_type == "code"]


def _python(source: str) -> str:
    """A cell's source without IPython magics, so that it parses as Python."""
    return "\n".join("" if line.lstrip().startswith("%") else line for line in source.splitlines())


def test_the_notebooks_are_there_and_listed_in_their_readme():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED
    readme = (ROOT / "notebooks" / "README.md").read_text()
    for name in EXPECTED:
        assert f"{name}.ipynb" in readme
    assert "make notebooks" in readme


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_executed_and_uses_only_the_public_api(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    code = _code(nb)
    assert 'QUICK = os.environ.get("BAYES_MODIRL_QUICK") == "1"' in code[0]
    cells = [c for c in nb.cells if c.cell_type == "code"]
    # stored with the outputs of one complete run, in order, without errors
    assert [c.execution_count for c in cells] == list(range(1, len(cells) + 1))
    assert not [o for c in cells for o in c.outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for c in cells for o in c.outputs)
    # the package only as `import bayes_modirl as bm`, and only names in bm.__all__
    imports = []
    for source in code:
        for node in ast.walk(ast.parse(_python(source))):
            if isinstance(node, ast.Import):
                imports += [(a.name, a.asname) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                imports.append((node.module, None))
    ours = [i for i in imports if i[0] and i[0].split(".")[0] == "bayes_modirl"]
    assert ours == [("bayes_modirl", "bm")], ours
    used = set(re.findall(r"\bbm\.(\w+)", "\n".join(code)))
    assert used <= set(bm.__all__), used - set(bm.__all__)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_small_size(path, tmp_path, monkeypatch):
    work = tmp_path / "notebooks"
    work.mkdir()
    monkeypatch.setenv("BAYES_MODIRL_QUICK", "1")  # the kernel inherits this environment
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=300, resources={"metadata": {"path": str(work)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and traceback, on an error
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "quick = True" in text
