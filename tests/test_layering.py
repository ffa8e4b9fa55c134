"""The package's layers import one way: experiments -> agents -> policies, experiments -> envs,
experiments -> models -> envs and policies,
integrations -> policies/envs/agents, and nothing but the command line imports the command line.

Every import statement of every module counts, function-local ones included (parsed with
``ast``, relative imports resolved), so a late ``import`` inside a function cannot hide an arrow
that runs back up.
"""

import ast
from pathlib import Path

import pytest

import sparsepolicy

SOURCE = Path(sparsepolicy.__file__).parent
#: The modules every layer may use, which import no layer themselves.
HELPERS = ("_atomic", "_fields", "_hardware", "_imports", "_memory", "_threads")
LAYERS = ("agents", "cli", "envs", "experiments", "integrations", "models", "policies", *HELPERS)

#: ``rule: (importing layers, layers they must not import)``.
RULES = {
    "policies stand alone": (
        ("policies",),
        ("agents", "envs", "experiments", "integrations", "models"),
    ),
    "envs stand alone": (
        ("envs",),
        ("agents", "experiments", "integrations", "models", "policies"),
    ),
    "agents build on policies, never on envs or experiments": (
        ("agents",),
        ("envs", "experiments", "integrations", "models"),
    ),
    "models fit envs' dynamics with policies' regression, never agents or experiments": (
        ("models",),
        ("agents", "experiments", "integrations"),
    ),
    "integrations adapt policies, envs and agents, never experiments": (
        ("integrations",),
        ("experiments",),
    ),
    "helpers import no layer": (HELPERS, LAYERS),
    "nothing in the library imports the command line": (
        (*(layer for layer in LAYERS if layer != "cli"), "__init__"),
        ("cli",),
    ),
}


def _module_name(path: Path, root: Path = SOURCE) -> tuple[str, ...]:
    """``("sparsepolicy", "envs", "ks")`` for ``root/envs/ks.py``; a package's ``__init__.py``
    is the package itself."""
    parts = ("sparsepolicy", *path.relative_to(root).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _layer(module: tuple[str, ...]) -> str:
    """The layer a module of ``sparsepolicy`` belongs to (``"__init__"``: the package itself)."""
    return module[1] if len(module) > 1 else "__init__"


def imports(path: Path, root: Path = SOURCE) -> list[tuple[int, tuple[str, ...]]]:
    """Every ``sparsepolicy`` module that ``path`` (below the package's ``root``) imports, as
    ``(line, module parts)``; ``from sparsepolicy import envs`` names ``sparsepolicy.envs``."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [tuple(alias.name.split(".")) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            module = (*base, *(node.module.split(".") if node.module else ()))
            targets = [module] if len(module) > 1 else [(*module, a.name) for a in node.names]
        else:
            continue
        found += [(node.lineno, t) for t in targets if t[0] == "sparsepolicy"]
    return found


def violations(importers: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    """``file:line imports module`` for each import of a ``forbidden`` layer by an
    ``importers`` layer."""
    out = []
    for path in sorted(SOURCE.rglob("*.py")):
        if _layer(_module_name(path)) not in importers:
            continue
        for line, module in imports(path):
            if _layer(module) in forbidden and _layer(module) != _layer(_module_name(path)):
                out.append(f"{path.relative_to(SOURCE)}:{line} imports {'.'.join(module)}")
    return out


@pytest.mark.parametrize("rule", RULES)
def test_imports_point_one_way(rule):
    importers, forbidden = RULES[rule]
    assert violations(importers, forbidden) == [], rule


def test_every_module_belongs_to_a_layer_the_rules_know():
    """A new subpackage has to be given its place in ``RULES``."""
    layers = {_layer(_module_name(path)) for path in SOURCE.rglob("*.py")}
    known = {*LAYERS, "__init__", "__main__"}
    assert layers <= known, sorted(layers - known)


def test_the_parser_sees_every_kind_of_import(tmp_path):
    """Absolute, ``from sparsepolicy import x``, relative and function-local imports all count."""
    (tmp_path / "policies").mkdir()
    bad = tmp_path / "policies" / "bad.py"
    bad.write_text(
        "import sparsepolicy.envs.ks\n"
        "from sparsepolicy import agents\n"
        "from ..experiments import train\n"
        "def late():\n"
        "    from sparsepolicy.cli import main\n"
    )
    assert [m for _, m in imports(bad, tmp_path)] == [
        ("sparsepolicy", "envs", "ks"),
        ("sparsepolicy", "agents"),
        ("sparsepolicy", "experiments"),
        ("sparsepolicy", "cli"),
    ]
