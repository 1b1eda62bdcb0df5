"""The package's layout: imports run one way through the wings, with no circle; files stay small.

Read from the source with `ast` (nothing is imported), so an import anywhere counts: at the top,
inside a function, under `if TYPE_CHECKING`.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"

# Top to bottom: a wing may import the wings below it, never one above or beside it.
WINGS = [("cli",), ("experiment", "teleop"), ("record",), ("tasks",), ("devices",), ("learn",), ("data",),
         ("sim",), ("utils",)]
RANK = {wing: rank for rank, level in enumerate(WINGS) for wing in level}
MAX_LINES = 500


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that `name` imports (`from pkg import sub` counts as `pkg.sub`)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = {f"{target}.{a.name}" for a in node.names} & known
            found |= subs if subs else {target}
    return {m for m in found if m in known}


def wing(name: str) -> str | None:
    """The wing a module is in; None for the package root (which holds only the version)."""
    parts = name.split(".")
    if len(parts) == 1:
        return None
    return parts[1] if parts[1] in RANK else "cli"          # cli.py, __main__.py: the top


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports(name, path, set(mods)) for name, path in mods.items()}


def test_the_root_package_imports_nothing_of_its_own():
    assert graph()["workbench"] == set()


def test_every_module_is_in_a_wing():
    assert {wing(m) for m in modules()} - {None} <= set(RANK)
    loose = sorted(m for m in modules() if wing(m) == "cli")
    assert loose == ["workbench.__main__", "workbench.cli"]


def test_imports_run_down_the_wings():
    wrong = []
    for src, targets in graph().items():
        for dst in targets:
            a, b = wing(src), wing(dst)
            if b is None or a == b:
                continue
            if a is None or RANK[a] >= RANK[b]:
                wrong.append(f"{src} -> {dst} ({a} may import only wings below it)")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_circle():
    g = graph()
    state: dict[str, int] = {}          # 1: on the current path, 2: done
    circles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(g[node]):
            if state.get(nxt) == 1:
                circles.append(" -> ".join(path[path.index(nxt):] + [node, nxt]) if nxt in path else f"{node} -> {nxt}")
            elif nxt not in state:
                visit(nxt, path + [node])
        state[node] = 2

    for node in sorted(g):
        if node not in state:
            visit(node, [])
    assert not circles, "\n".join(circles)


def test_modules_are_small_and_say_what_they_are():
    for name, path in modules().items():
        text = path.read_text()
        assert len(text.splitlines()) <= MAX_LINES, f"{path}: over {MAX_LINES} lines"
        if name != "workbench.__main__":
            assert ast.get_docstring(ast.parse(text)), f"{path}: no module docstring"


def test_the_checker_sees_a_circle_and_an_upward_import(tmp_path, monkeypatch):
    """The checks above can fail: a sim module importing the world's caller is caught twice."""
    fake = tmp_path / "workbench"
    for rel, text in {"__init__.py": '"""r."""\n', "sim/__init__.py": '"""s."""\n',
                      "sim/a.py": '"""a."""\nfrom .b import x\n', "sim/b.py": '"""b."""\nfrom . import a\n',
                      "utils/__init__.py": '"""u."""\n', "utils/c.py": '"""c."""\nfrom ..sim.a import y\n'}.items():
        (fake / rel).parent.mkdir(parents=True, exist_ok=True)
        (fake / rel).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    g = graph()
    assert g["workbench.sim.a"] == {"workbench.sim.b"} and g["workbench.sim.b"] == {"workbench.sim.a"}
    assert g["workbench.utils.c"] == {"workbench.sim.a"}
    for check in (test_no_import_circle, test_imports_run_down_the_wings):
        try:
            check()
        except AssertionError:
            continue
        raise AssertionError(f"{check.__name__} passed on a broken layout")
