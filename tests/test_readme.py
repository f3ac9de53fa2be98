"""The README's commands and Python example match the code."""

import re
from pathlib import Path

import matplotlib

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_the_two_commands_and_ci_runs_the_test_one():
    first_block = re.search(r"```sh\n(.*?)```", README, re.S).group(1).splitlines()
    commands = [line.split("#")[0].strip() for line in first_block]
    assert commands == ["make demo", "make test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "\nmake test\n" in ci


def test_readme_python_example_runs(tmp_path, monkeypatch):
    matplotlib.use("Agg")
    block = re.search(r"## Python\n\n```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    # the example's fit at the default NUTS size takes a few seconds
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    res = namespace["res"]
    assert res.fits[0].summary["n_steps"] == 1200
    assert namespace["F"].shape == (1200, 3, 5)


def test_every_cli_command_in_the_readme_exists():
    from bayes_modirl.workflow.cli import COMMANDS

    used = set(re.findall(r"^bayes-modirl (\w+)", README, re.M))
    assert used <= set(COMMANDS), used - set(COMMANDS)


def test_readme_world_file_is_a_valid_world():
    import tomllib

    from bayes_modirl.world.worldfile import parse_world

    block = re.search(r"## Your own experiment\n.*?```toml\n(.*?)```", README, re.S).group(1)
    cfg = parse_world(tomllib.loads(block), "README.md")
    assert cfg.module_names == ("target", "coin", "obstacle", "walkway")


def test_the_layout_section_names_every_module_of_each_layer():
    """ "How the code is laid out" matches the tree: each layer's paragraph names every
    module in its folder, and no module that is not there."""
    section = README.split("## How the code is laid out", 1)[1].split("\n## ", 1)[0]
    for layer in ("world", "inference", "workflow"):
        paragraph = section.split(f"**`{layer}/`**", 1)[1].split("\n- **", 1)[0]
        named = set(re.findall(r"`(\w+\.py)`", paragraph))
        files = {p.name for p in (ROOT / "bayes_modirl" / layer).glob("*.py")}
        assert named == files - {"__init__.py"}, (layer, named ^ (files - {"__init__.py"}))
