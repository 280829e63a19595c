"""The house rules the imports draw: the planner used through its public API
only, companion/ importing nothing from sitl/, and no import circle."""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("companion", "sitl")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_imports(path: Path) -> set[str]:
    """The project modules a file imports, anywhere in it (an import deferred
    into a function, or for type checking only, still ties the two)."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names if _is_module(f"{base}.{a.name}")]
            # `from . import masks` needs the sub-module, not the package it sits in
            names = subs if subs and len(subs) == len(node.names) else [base] + subs
        else:
            continue
        out |= {n for n in names if n.split(".")[0] in PACKAGES and _is_module(n)}
    return out - {me}


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    return {module_name(p): module_imports(p) for p in files}


def test_every_module_of_the_planner_is_behind_its_public_api():
    """The lint rule names each of companion/sorts' modules: one added later
    and not listed there could be imported past the package's __all__."""
    banned = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["ruff"]["lint"][
        "flake8-tidy-imports"]["banned-api"]
    modules = {f"companion.sorts.{p.stem}" for p in (ROOT / "companion" / "sorts").glob("*.py")
               if p.stem != "__init__"}
    assert modules <= set(banned), sorted(modules - set(banned))


def test_the_companion_imports_nothing_from_the_simulation():
    g = graph()
    bad = {m: sorted(i for i in deps if i.startswith("sitl")) for m, deps in g.items()
           if m.startswith("companion") and any(i.startswith("sitl") for i in deps)}
    assert not bad, bad


def test_there_is_no_import_circle():
    """Between modules, and between the packages of
    companion/ (a sub-package is a room: no two import each other)."""
    g = graph()
    assert not _cycle(g), " -> ".join(_cycle(g))
    rooms: dict[str, set[str]] = {}
    for m, deps in g.items():
        room = ".".join(m.split(".")[:2])
        rooms.setdefault(room, set()).update(".".join(d.split(".")[:2]) for d in deps)
    rooms = {r: {d for d in deps if d != r and d in rooms and _is_package(d)} for r, deps in rooms.items()
             if _is_package(r)}
    assert not _cycle(rooms), " -> ".join(_cycle(rooms))


def _is_package(name: str) -> bool:
    return (ROOT.joinpath(*name.split(".")) / "__init__.py").is_file()


def _cycle(g: dict[str, set[str]]) -> list[str]:
    """One cycle of the graph, or [] (depth-first, three colours)."""
    colour, stack = {}, []

    def visit(n):
        colour[n] = 1
        stack.append(n)
        for d in sorted(g.get(n, ())):
            if colour.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in colour:
                found = visit(d)
                if found:
                    return found
        colour[n] = 2
        stack.pop()
        return []

    for n in sorted(g):
        if n not in colour:
            found = visit(n)
            if found:
                return found
    return []


def test_the_commands_help_imports_no_plotting_learning_or_flight_dynamics():
    """`sitl --help` and `companion --help` answer without matplotlib, torch or
    jsbsim (seconds of imports before a word of help): those load with the
    command that needs them."""
    import subprocess
    import sys
    for prog in ("sitl", "companion"):
        code = (f"import sys\nfrom {prog}.cli import build_parser\n"
                f"try:\n    build_parser().parse_args(['--help'])\nexcept SystemExit:\n    pass\n"
                "print(sorted(m for m in ('matplotlib', 'torch', 'jsbsim') if m in sys.modules))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
        assert out.stdout.strip().splitlines()[-1] == "[]", (prog, out.stdout[-300:])
