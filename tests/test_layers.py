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
