"""What the wheel holds and who checks it: package data, the docs and install check in CI."""

import fnmatch
import os
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "bayes_modirl"


def test_every_data_file_of_the_package_is_declared_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["package-data"]["bayes_modirl"]
    # bayes_modirl/data links to the repository's data/: walk through the link
    data = [
        (Path(folder) / name).relative_to(PACKAGE).as_posix()
        for folder, _, names in os.walk(PACKAGE, followlinks=True)
        for name in names
        if Path(name).suffix not in (".py", ".pyc") and "__pycache__" not in Path(folder).parts
    ]
    assert data, "no package data found"
    missing = [f for f in data if not any(fnmatch.fnmatch(f, pat) for pat in patterns)]
    assert not missing, f"not in [tool.setuptools.package-data]: {missing}"
    # the example study lives in the repository's top-level data/, which the package links
    assert (PACKAGE / "data").is_symlink() and (ROOT / "data" / "example" / "layout.csv").is_file()


def test_ci_builds_the_docs_and_runs_the_install_check_after_the_tests():
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.index("\nmake test\n") < ci.index("\nmake docs\n")
    assert ci.index("\nmake test\n") < ci.index("\nbash scripts/check_install.sh\n")
    makefile = (ROOT / "Makefile").read_text()
    assert "bash scripts/check_install.sh" in makefile
    docs = makefile[makefile.index("\ndocs:") :].split("\n\n")[0]
    assert "sphinx" in docs and " -W " in docs and " -n " in docs and "--keep-going" in docs
    script = (ROOT / "scripts" / "check_install.sh").read_text()
    assert "set -euo pipefail" in script
    assert "sha256" in script and "demo --quick" in script and "fit " in script
