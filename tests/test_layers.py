"""The layers of docs/design.md#layers: each package of tomoscope imports only from the rows
above it, module-level and function-level imports alike (read from the source, not run)."""

import ast
from pathlib import Path

import tomoscope

ROOT = Path(tomoscope.__file__).resolve().parent

BASE = {"atomic", "cache", "paths", "serialize"}
ALLOWED: dict[str, set[str]] = {
    **{name: set() for name in BASE},
    "atmosphere": {"atomic", "paths"},
    "fourier": {"atmosphere.profile", "cache"},
    "database": {"atmosphere", "fourier", "atomic", "paths", "serialize"},
    "analysis": {"atmosphere", "fourier", "database", "serialize"},
    "service": {"atmosphere", "fourier", "database", "atomic"},
}
ALLOWED["api"] = BASE | {"atmosphere", "fourier", "database", "analysis", "service"}
ALLOWED["cli"] = ALLOWED["api"] | {"api"}
"""What each package may import from tomoscope (``cli`` reaches ``api`` only for ``serve`` and
``report``, held below)."""


def _imports(path: Path) -> set[str]:
    """The tomoscope modules ``path`` imports, as dotted names below ``tomoscope``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    package = parts if path.name == "__init__.py" else parts[:-1]
    package = [p for p in package if p != "__init__"]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text("utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                names = [".".join(["tomoscope", *base, *([node.module] if node.module else [])])]
            else:
                names = [node.module or ""]
        else:
            continue
        out.update(n.removeprefix("tomoscope.") for n in names if n.startswith("tomoscope."))
    return out


def _allowed(importer: str, target: str) -> bool:
    return target.split(".")[0] == importer or any(
        target == a or target.startswith(a + ".") for a in ALLOWED[importer])


def test_no_package_imports_a_layer_above_it() -> None:
    wrong = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        importer = rel.parts[0].removesuffix(".py")
        if importer == "__init__":
            continue
        for target in sorted(_imports(path)):
            if not _allowed(importer, target):
                wrong.append(f"{rel}: {target}")
            elif importer == "cli" and target.split(".")[0] == "api":
                if rel.name not in ("serve.py", "report.py"):
                    wrong.append(f"{rel}: {target} (the command line reaches api only to serve "
                                 "and to report)")
    assert wrong == []
