"""Issue 13's import rule, over every Python file of the repository: no module outside a
package imports that package's private (``_``-prefixed) modules. (A package's own modules
may; anything else imports the public ones, e.g. `stridelab.backends.pinocchio.contact`.)"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository root is the package `stridelab`
SKIP = {".venv", "build", "out", "stridelab.egg-info", ".git"}


def _module_name(path: Path) -> list[str]:
    parts = ["stridelab", *path.relative_to(ROOT).with_suffix("").parts]
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path):
    """(line, absolute dotted name) of every module ``path`` imports."""
    tree = ast.parse(path.read_text(), str(path))
    here = _module_name(path)
    pkg = here if path.name == "__init__.py" else here[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")
        elif isinstance(node, ast.ImportFrom):
            base = (pkg[: len(pkg) - node.level + 1] if node.level else []) + (
                node.module.split(".") if node.module else []
            )
            yield node.lineno, base
            for a in node.names:  # `from pkg import _private` imports a module too
                yield node.lineno, [*base, a.name]


def test_no_module_imports_a_private_module_of_another_package():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        if SKIP & set(path.relative_to(ROOT).parts):
            continue
        here = _module_name(path)
        for line, name in _imports(path):
            if not name or name[0] != "stridelab":
                continue
            for i, part in enumerate(name):
                if part.startswith("_") and not part.startswith("__"):
                    owner = name[:i]  # the package the private module belongs to
                    # a private *module* (not a private name in a module) seen from outside
                    target = ROOT.joinpath(*name[1 : i + 1])
                    is_module = (
                        target.with_suffix(".py").exists()
                        or target.is_dir()
                        or any(target.parent.glob(target.name + ".*.so"))
                        or target.with_suffix(".pyx").exists()
                    )
                    if is_module and here[: len(owner)] != owner:
                        bad.append(
                            f"{path.relative_to(ROOT)}:{line} imports {'.'.join(name[: i + 1])}"
                        )
                    break
    bad = sorted(set(bad))
    assert not bad, "private modules imported from outside their package:\n" + "\n".join(bad)
