"""Sphinx configuration of the documentation site (``make docs``).

The API pages list every name of ``bayes_modirl.__all__`` and ``bayes_modirl.inference.__all__``
(autosummary, one page per name, with the numpydoc docstring: signature, parameters, shapes);
the lists are generated from ``__all__`` at build time into ``api/`` (ignored by git), so a new
public name is documented without editing anything here. The Markdown pages of ``docs/`` are
read by myst-parser. Built with ``-W --keep-going -n``: every warning, including a cross
reference to a name that does not exist, fails the build.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import sys
from pathlib import Path

from sphinx.pycode import ModuleAnalyzer

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import bayes_modirl  # noqa: E402
import bayes_modirl.inference  # noqa: E402

project = "bayes_modirl"
author = "bayes_modirl developers"
copyright = "bayes_modirl developers (MIT licence)"
release = version = bayes_modirl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = ["_build", "_templates"]
html_theme = "alabaster"
html_title = f"bayes_modirl {release}"
html_static_path: list[str] = []

autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "signature"
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
# The README's fit.json example is JSON with "..." in it; it is shown as plain text.
suppress_warnings = ["myst.header", "misc.highlighting_failure"]

# Every warning fails the build; among them, a reference to a name the site does not know.
nitpicky = True
# Without network access there is no intersphinx: names of other libraries stay plain text.
EXTERNAL = (
    "numpy",
    "np",
    "jax",
    "jnp",
    "jaxlib",
    "numpyro",
    "pandas",
    "pd",
    "xarray",
    "arviz",
    "arviz_base",
    "arviz_stats",
    "arviz_plots",
    "az",
    "matplotlib",
    "scipy",
    "optax",
    "pathlib",
    "os",
    "collections",
    "dataclasses",
    "functools",
    "typing",
    "Array",
    "ArrayLike",
)
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(EXTERNAL)})(\..*)?"),
    # docs/*.md link to ../README.md for readers on the forge; here it is the front page
    ("myst", r".*/README"),
]

# -- API pages generated from __all__ ------------------------------------------------------

API = {
    "bayes_modirl": (
        "The package: world, workflow",
        "``import bayes_modirl as bm``: the world layer (configuration, layouts, unit Q-tables,\n"
        "the walker), the workflow layer (CSV files, encoding, fitting, reports, the paper's\n"
        "experiments) and the package's errors.",
    ),
    "bayes_modirl.inference": (
        "Inference: arrays in, posteriors out",
        "``bayes_modirl.inference``: pure functions over arrays: the likelihood, the NumPyro\n"
        "models, NUTS and Gridwalk, point estimators, diagnostics and summaries. ``F`` is the\n"
        "feature tensor of shape (T, N, A), ``actions`` the observed actions (T,).",
    ),
}


def _kind(obj: object) -> str:
    if inspect.isclass(obj):
        return "Exceptions and warnings" if issubclass(obj, BaseException) else "Classes"
    return "Functions" if callable(obj) else "Constants"


def _write_api_pages() -> None:
    """``api/<module>.rst``: the module's ``__all__`` by kind, each an autosummary table."""
    out = HERE / "api"
    out.mkdir(exist_ok=True)
    for modname, (title, intro) in API.items():
        module = importlib.import_module(modname)
        groups: dict[str, list[str]] = {}
        for name in sorted(module.__all__, key=str.lower):
            if not name.startswith("__"):
                groups.setdefault(_kind(getattr(module, name)), []).append(name)
        lines = [title, "=" * len(title), "", intro, "", f".. currentmodule:: {modname}", ""]
        for kind in ("Functions", "Classes", "Exceptions and warnings", "Constants"):
            if kind in groups:
                lines += [kind, "-" * len(kind), "", ".. autosummary::", "   :toctree: generated"]
                if kind == "Constants":
                    lines.append("   :template: autosummary/data.rst")
                lines += ["", *(f"   {name}" for name in groups[kind]), ""]
        text = "\n".join(lines)
        path = out / f"{modname}.rst"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def _write_module_page() -> None:
    """``api/modules.rst``: every module's docstring (what it is for), by layer, no members."""
    names = sorted(
        m.name
        for m in pkgutil.walk_packages(bayes_modirl.__path__, "bayes_modirl.")
        if not m.name.rpartition(".")[2].startswith("_")
    )
    title = "Modules"
    lines = [
        title,
        "=" * len(title),
        "",
        "What each module of the package is for (its docstring). The functions and classes",
        "themselves are documented under their public names on the two pages before.",
        "",
    ]
    public = set(_public_names().values())
    for name in names:
        lines += [f".. automodule:: {name}"]
        if name in public:  # a module named like the function it defines: one index entry
            lines.append("   :no-index:")
        lines.append("")
    text = "\n".join(lines)
    path = HERE / "api" / "modules.rst"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


# -- references to a public object by the module that defines it ----------------------------


def _public_names() -> dict[int, str]:
    """id(object) -> the name it is documented under (``bayes_modirl.X``, ``...inference.X``)."""
    names: dict[int, str] = {}
    for modname in API:
        module = importlib.import_module(modname)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj) or inspect.isroutine(obj):
                names.setdefault(id(obj), f"{modname}.{name}")
    return names


_PUBLIC: dict[int, str] = {}


_MISSING = object()


def _lookup(target: str) -> object:
    """The object a dotted name ``bayes_modirl.a.b.C.m`` stands for, or ``_MISSING``."""
    parts = target.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr, _MISSING)
            if obj is _MISSING:
                break
        return obj
    return _MISSING


def _public_target(target: str) -> str | None:
    """The documented name of the object ``target`` names by its defining module, if any."""
    obj = _lookup(target)
    if id(obj) in _PUBLIC:
        return _PUBLIC[id(obj)]
    owner, _, member = target.rpartition(".")  # a method or attribute of a public class
    cls = _lookup(owner) if owner else _MISSING
    if id(cls) in _PUBLIC:
        return f"{_PUBLIC[id(cls)]}.{member}"
    return None


def _documented_object(docname: str) -> object | None:
    """The public object a generated API page (``api/generated/<public name>``) documents."""
    head, _, name = docname.rpartition("/")
    obj = _lookup(name) if head == "api/generated" else _MISSING
    return None if obj is _MISSING else obj


def _candidates(node) -> list[str]:
    """Full dotted names a reference may mean: relative to the class and module it was
    written in (the docstring's own module, not only the public page's), then absolute."""
    target = node.get("reftarget", "").lstrip(".~")
    scopes = []
    module, cls = node.get("py:module"), node.get("py:class")
    if module and cls:
        scopes.append(f"{module}.{cls}")
    if module:
        scopes.append(module)
    obj = _documented_object(node.get("refdoc", ""))
    home = getattr(obj, "__module__", None)
    if home:
        if inspect.isclass(obj):
            scopes.append(f"{home}.{obj.__qualname__}")
        scopes.append(home)
    names = [f"{scope}.{target}" for scope in scopes] + [target]
    return [n for n in names if n.split(".")[0] == "bayes_modirl"]


def _resolve_alias(app, env, node, contnode):
    """Resolve a reference to one of the package's objects that Sphinx did not find.

    The API pages document each public object once, under its public name
    (``bayes_modirl.load_qtables``); a docstring may name it by the module that defines it
    (``bayes_modirl.world.qtables.load_qtables``) or relative to that module: such a reference
    links to the public page. A reference to an object that exists but is not public (a
    helper, a module constant) is shown as code without a link. A reference to a name that
    does not exist stays unresolved, and fails the build.
    """
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    for name in _candidates(node):
        public = _public_target(name)
        if public is not None and public != node.get("reftarget"):
            new = node.deepcopy()
            new["reftarget"] = public
            found = domain.resolve_xref(
                env, node["refdoc"], app.builder, node["reftype"], public, new, contnode
            )
            if found is not None:
                return found
        if _lookup(name) is not _MISSING:
            return contnode
    return None


def _signature(app, what, name, obj, options, signature, return_annotation):
    """Show a dataclass field's ``default_factory`` as ``...`` (``<factory>`` does not parse)."""
    if signature and "<factory>" in signature:
        signature = signature.replace("<factory>", "...")
    return signature, return_annotation


def _constant_doc(app, what, name, obj, options, lines):
    """A public constant's text is its ``#:`` comment where it is defined, not its type's."""
    if what != "data":
        return
    short = name.rpartition(".")[2]
    for modname, module in sorted(sys.modules.items()):
        if modname.split(".")[0] != "bayes_modirl" or getattr(module, short, _MISSING) is not obj:
            continue
        docs = ModuleAnalyzer.for_module(modname).find_attr_docs().get(("", short))
        if docs:
            lines[:] = list(docs)
            return
    lines[:] = []


def setup(app):
    """Register the alias resolver and the signature fix."""
    _PUBLIC.update(_public_names())
    _write_api_pages()
    _write_module_page()
    app.connect("missing-reference", _resolve_alias)
    app.connect("autodoc-process-signature", _signature)
    app.connect("autodoc-process-docstring", _constant_doc)
