"""Package layering: the per-frame solver and the refinement never import each other.

Both depend on the shared layers (wbr.geometry, wbr.qp, wbr.robot, ...); an import between them
would couple their rewrites. Checked on the source (every import statement, function-level ones
included) so that no lazy import hides a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

WBR = Path(__file__).resolve().parents[1] / "wbr"


def _imported_modules(path: Path) -> set[str]:
    """Absolute module names imported anywhere in ``path`` (relative imports resolved)."""
    package = ".".join(path.relative_to(WBR.parent).with_suffix("").parts)
    if path.name == "__init__.py":
        package = package.rsplit(".", 1)[0] + "." + "__init__"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: -node.level]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{alias.name}" for alias in node.names)
    return out


@pytest.mark.parametrize(("package", "forbidden"), [("solve", "wbr.refine"), ("refine", "wbr.solve")])
def test_solve_and_refine_do_not_import_each_other(package: str, forbidden: str) -> None:
    offenders = [
        f"{path.relative_to(WBR.parent)} imports {name}"
        for path in sorted((WBR / package).rglob("*.py"))
        for name in sorted(_imported_modules(path))
        if name == forbidden or name.startswith(forbidden + ".")
    ]
    assert not offenders, "\n".join(offenders)


def test_geometry_imports_no_stage() -> None:
    """wbr.geometry is shared by every stage, so it imports none of them (only numpy, scipy, coal)."""
    offenders = [
        f"{path.relative_to(WBR.parent)} imports {name}"
        for path in sorted((WBR / "geometry").rglob("*.py"))
        for name in sorted(_imported_modules(path))
        if name.startswith("wbr")
    ]
    assert not offenders, "\n".join(offenders)


def test_learn_features_import_neither_torch_nor_the_pipeline() -> None:
    """The learned prior's features are pure: the pipeline imports the prior, the prior the features."""
    names = _imported_modules(WBR / "learn" / "features.py")
    assert not {n for n in names if n.split(".")[0] == "torch" or n.startswith(("wbr.pipeline", "wbr.learn.dataset"))}


def test_no_private_name_crosses_packages() -> None:
    """``from wbr.a.b import _name`` only inside package ``wbr.a`` (private names stay private)."""
    offenders = []
    for path in sorted(WBR.rglob("*.py")):
        own = path.relative_to(WBR).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith("wbr."):
                other = (node.module or "").split(".")[1]
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                if private and other != own:
                    offenders.append(f"{path.relative_to(WBR.parent)}: from {node.module} import {', '.join(private)}")
    assert not offenders, "\n".join(offenders)
