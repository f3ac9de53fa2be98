"""The shape of the package's code (DESIGN.md §5): inference imports neither the world nor
the workflow layer, no function runs past 120 lines, no public function takes more than 12
parameters."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "bayes_modirl"
SOURCES = sorted(PACKAGE.rglob("*.py"))
MAX_LINES = 120
MAX_PARAMETERS = 12


def _functions(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield node


def _imported(path: Path) -> set[str]:
    """The modules ``path`` imports, absolute (relative imports resolved)."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = parts[: len(parts) - node.level] if node.level else ()
            names.add(".".join([*base, *([node.module] if node.module else [])]))
    return names


def test_there_are_sources():
    assert len(SOURCES) > 50


def test_inference_sees_arrays_and_never_the_world():
    offending = {
        str(p.relative_to(PACKAGE)): sorted(
            m for m in _imported(p) if m.startswith(("bayes_modirl.world", "bayes_modirl.workflow"))
        )
        for p in (PACKAGE / "inference").rglob("*.py")
    }
    assert {k: v for k, v in offending.items() if v} == {}


def test_no_function_runs_past_120_lines():
    long = [
        f"{p.relative_to(PACKAGE)}:{f.lineno} {f.name} ({f.end_lineno - f.lineno + 1} lines)"
        for p in SOURCES
        for f in _functions(p)
        if f.end_lineno - f.lineno + 1 > MAX_LINES
    ]
    assert long == []


def test_no_public_function_takes_more_than_12_parameters():
    def count(f) -> int:
        a = f.args
        n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
        return n - (1 if a.args and a.args[0].arg in ("self", "cls") else 0)

    wide = [
        f"{p.relative_to(PACKAGE)}:{f.lineno} {f.name} ({count(f)})"
        for p in SOURCES
        if not p.name.startswith("_") or p.name == "__init__.py"
        for f in _functions(p)
        if not f.name.startswith("_") and count(f) > MAX_PARAMETERS
    ]
    assert wide == []
