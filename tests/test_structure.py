"""The house rules, read from the source: which package may import which, module and function sizes,
and imports inside functions (DESIGN.md, "Package layout")."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "talkinghead"

BASE = {"talkinghead", "errors", "files", "series", "npz", "processes"}
"""Imported by anything: the version, the error type, safe file writing, per-frame series helpers,
reading .npz files, ending child processes."""
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "files": {"errors"},
    "series": {"errors"},
    "npz": {"errors"},
    "processes": set(),
    "cache": set(),
    "markup": {"markup"},
    "speech": {"cache", "markup", "speech"},
    "vision": {"vision"},
    "models": {"vision", "models"},
    "database": {"speech", "vision", "models", "database"},
    "analysis": {"speech", "vision", "models", "database", "analysis"},
    "synthesis": {"markup", "speech", "vision", "models", "database", "synthesis"},
    "export": {"speech", "database", "synthesis", "export"},
    "evaluate": {"speech", "vision", "models", "database", "analysis", "synthesis", "evaluate"},
    "optimize": {"speech", "vision", "models", "database", "analysis", "synthesis", "evaluate", "optimize"},
    "studio": {"cache", "markup", "speech", "vision", "models", "database", "analysis", "export", "studio"},
    "app": {
        "cache",
        "markup",
        "speech",
        "vision",
        "models",
        "database",
        "analysis",
        "synthesis",
        "export",
        "evaluate",
        "optimize",
        "studio",
        "app",
    },
    "cli": {"app", "server"},
    "server": {"app"},
}
"""Per package (or top-level module): the packages it may import besides :data:`BASE`. The data flows
one way: speech and vision never import each other; the database stores, the analysis fills it;
synthesis never looks at evaluation, optimisation or the studio; the shells (cli, server, app) are on top."""
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
LONG_FUNCTION_NOTE = "# long:"
"""A function may exceed :data:`MAX_FUNCTION_LINES` when its first body line is a comment saying why."""
LAZY_NOTE = "# heavy:"
"""An import inside a function must be of a third-party module and carry this comment, with its reason,
on its line or the line above."""


@dataclass(frozen=True)
class Finding:
    module: str
    line: int
    rule: str

    def __str__(self) -> str:
        return f"{self.module}:{self.line}: {self.rule}"


def package_of(module: str) -> str:
    """``talkinghead.synthesis.render`` → ``synthesis``; ``talkinghead.errors`` → ``errors``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def check_source(module: str, source: str) -> list[Finding]:
    """Every broken house rule in the source of ``module`` (its dotted name)."""
    tree = ast.parse(source)
    lines = source.splitlines()
    mine = package_of(module)
    allowed = BASE | ALLOWED.get(mine, set()) | {mine}
    out = []
    if len(lines) > MAX_MODULE_LINES:
        out.append(Finding(module, len(lines), f"module of {len(lines)} lines (> {MAX_MODULE_LINES})"))
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and (node.module or "").startswith("talkinghead")
        ):
            target = package_of(node.module) if node.module != "talkinghead" else "talkinghead"
            if target not in allowed:
                out.append(Finding(module, node.lineno, f"{mine} must not import {node.module}"))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            out += _function_findings(module, node, lines)
    return out


def _function_findings(
    module: str, fn: ast.FunctionDef | ast.AsyncFunctionDef, lines: list[str]
) -> list[Finding]:
    out = []
    length = (fn.end_lineno or fn.lineno) - fn.lineno + 1
    body = (
        fn.body[1:]
        if fn.body and isinstance(fn.body[0], ast.Expr) and isinstance(fn.body[0].value, ast.Constant)
        else fn.body
    )
    head = lines[fn.lineno - 1 : body[0].lineno if body else fn.lineno]  # the def line to its first statement
    if length > MAX_FUNCTION_LINES and not any(LONG_FUNCTION_NOTE in line for line in head):
        out.append(
            Finding(module, fn.lineno, f"function {fn.name} of {length} lines (> {MAX_FUNCTION_LINES})")
        )
    for node in ast.walk(fn):
        if not isinstance(node, ast.Import | ast.ImportFrom) or node is fn:
            continue
        names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
        internal = any(n.startswith("talkinghead") for n in names) or (
            isinstance(node, ast.ImportFrom) and node.level
        )
        if internal:
            out.append(
                Finding(module, node.lineno, f"import of {names[0]} inside {fn.name}: import it at the top")
            )
        elif not _noted(lines, node.lineno, node.end_lineno or node.lineno):
            out.append(
                Finding(
                    module, node.lineno, f"import of {names[0]} inside {fn.name} without '{LAZY_NOTE} reason'"
                )
            )
    return out


def _noted(lines: list[str], first: int, last: int) -> bool:
    """The :data:`LAZY_NOTE` is on the import's lines or above it, in its block of imports and comments."""
    if any(LAZY_NOTE in line for line in lines[first - 1 : last]):
        return True
    i = first - 2
    while i >= 0 and lines[i].strip().startswith(("#", "import ", "from ")):
        if LAZY_NOTE in lines[i]:
            return True
        i -= 1
    return False


def modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join(parts), path))
    return out


def test_every_module_keeps_the_house_rules():
    findings = [f for name, path in modules() for f in check_source(name, path.read_text(encoding="utf-8"))]
    assert not findings, "\n".join(map(str, findings))


def test_every_package_states_its_import_rule():
    for init in sorted(ROOT.glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert "import" in doc.lower(), f"{init}: the package docstring should state its import rule"


@pytest.mark.parametrize(
    ("module", "source", "rule"),
    [
        ("talkinghead.speech.x", "from talkinghead.vision.pose import Pose\n", "speech must not import"),
        (
            "talkinghead.synthesis.x",
            "from talkinghead.evaluate.objective import aggregate\n",
            "synthesis must not import",
        ),
        (
            "talkinghead.database.x",
            "from talkinghead.analysis.build import build_speaker\n",
            "database must not import",
        ),
        (
            "talkinghead.vision.x",
            "def f():\n    from talkinghead.errors import InputError\n",
            "import it at the top",
        ),
        ("talkinghead.vision.x", "def f():\n    import scipy\n", "without '# heavy:"),
        ("talkinghead.vision.x", "def f():\n" + "    x = 1\n" * 85, "function f of 86 lines"),
        ("talkinghead.vision.x", "x = 1\n" * 601, "module of 601 lines"),
    ],
)
def test_a_broken_rule_is_found(module: str, source: str, rule: str):
    found = check_source(module, source)
    assert any(rule in str(f) for f in found), found


def test_rules_that_hold_are_not_reported():
    ok = (
        "from talkinghead.errors import InputError\nfrom talkinghead.speech.timing import Timing\n"
        "def f():\n    import scipy  # heavy: only one figure needs it\n    return scipy\n"
        "def h():\n    # heavy: the other form\n    import av\n    return av\n"
        "def g():\n    # long: one table written out row by row\n" + "    x = 1\n" * 90
    )
    assert check_source("talkinghead.database.x", ok) == []
