"""The package layout: layers import only downwards, no import circles, short entry points.

Imports are read from the source (every ``import`` and ``from ... import`` anywhere in a
module, inside functions and ``TYPE_CHECKING`` blocks included), so a lazy import that
runs against the layers fails here too.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cvip_sim", "ident", "envs")
#: What each layer may import besides itself (thesis pipeline order, DESIGN.md).
ALLOWED: dict[str, set[str]] = {
    "ident": set(),
    "cvip_sim._version": set(),
    "cvip_sim.sim": {"ident", "cvip_sim._version"},
    "cvip_sim.experiments": {"ident", "cvip_sim._version", "cvip_sim.sim"},
    "cvip_sim.control": {"ident", "cvip_sim._version", "cvip_sim.sim", "cvip_sim.experiments"},
    "cvip_sim.viz": {"ident", "cvip_sim._version", "cvip_sim.sim", "cvip_sim.experiments"},
    "cvip_sim.sweep": {
        "ident",
        "cvip_sim._version",
        "cvip_sim.sim",
        "cvip_sim.experiments",
        "cvip_sim.control",
        "cvip_sim.viz",
    },
    "cvip_sim.cli": {
        "ident",
        "cvip_sim._version",
        "cvip_sim.sim",
        "cvip_sim.experiments",
        "cvip_sim.control",
        "cvip_sim.viz",
        "cvip_sim.sweep",
    },
    "envs": {
        "ident",
        "cvip_sim",
        "cvip_sim._version",
        "cvip_sim.sim",
        "cvip_sim.experiments",
        "cvip_sim.control",
        "cvip_sim.viz",
    },
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            name = ".".join(f.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            out[name] = f
    return out


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Project modules imported anywhere in ``path`` (``from pkg import mod`` resolved)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
            names += [
                f"{node.module}.{a.name}"
                for a in node.names
                if f"{node.module}.{a.name}" in MODULES
            ]
        else:
            continue
        found.update(n for n in names if n.split(".")[0] in PACKAGES)
    return found


def _layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "cvip_sim":
        return parts[0]
    return ".".join(parts[:2]) if len(parts) > 1 else "cvip_sim"


def test_every_layer_imports_only_the_layers_below_it():
    wrong = []
    for name, path in MODULES.items():
        own = _layer(name)
        if own == "cvip_sim":
            continue  # the package face: lazy short names for everything
        for dep in _imports(path):
            other = _layer(dep)
            if other != own and other not in ALLOWED[own]:
                wrong.append(f"{name} -> {dep}")
    assert not wrong, "imports against the layers:\n" + "\n".join(sorted(wrong))


def test_no_module_is_on_an_import_circle():
    graph = {name: {d for d in _imports(path) if d in MODULES} for name, path in MODULES.items()}

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            for d in graph[todo.pop()]:
                if d == goal:
                    return True
                if d not in seen:
                    seen.add(d)
                    todo.append(d)
        return False

    # A package and its own modules import each other by construction (the face hands
    # names on), so only pairs where neither contains the other count.
    circles = sorted(
        f"{a} <-> {b}"
        for a in graph
        for b in graph[a]
        if a < b and not b.startswith(a + ".") and not a.startswith(b + ".") and reaches(b, a)
    )
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_the_layer_check_sees_a_lazy_upward_import(tmp_path):
    # The scan must not miss an import inside a function (the kind that made circles).
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from cvip_sim.cli.demo_loop import run\n")
    assert "cvip_sim.cli.demo_loop" in _imports(src)


def test_the_short_entry_points_resolve_to_their_homes():
    import cvip_sim

    for name in cvip_sim.__all__:
        value = getattr(cvip_sim, name)
        if name != "__version__":
            assert value.__module__.startswith("cvip_sim."), name
    assert set(cvip_sim.__all__) == {"__version__", *cvip_sim._EXPORTS}
    with pytest.raises(AttributeError, match="no attribute 'Plnat'"):
        cvip_sim.Plnat  # noqa: B018


def test_importing_the_package_loads_no_numpy():
    # The command line limits the BLAS threads before numpy is first imported.
    code = "import sys, cvip_sim, cvip_sim.cli; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_importing_ident_loads_neither_scipy_signal_nor_scipy_stats():
    # Every spawned sweep or vector-env worker imports ident; scipy.signal and
    # scipy.stats cost seconds there and are needed only by a few functions.
    code = (
        "import sys, ident; "
        "print(sorted(m for m in ('scipy.signal', 'scipy.stats') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


#: Longest module without a written reason (issue 13: one job per module).
MAX_LINES = 600
#: The marker a longer module must carry in its docstring, followed by the reason.
LENGTH_REASON = "Length:"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_long_modules_say_why(name):
    path = MODULES[name]
    text = path.read_text()
    if text.count("\n") <= MAX_LINES:
        return
    doc = ast.get_docstring(ast.parse(text)) or ""
    assert LENGTH_REASON in doc, (
        f"{path.relative_to(ROOT)} has {text.count(chr(10))} lines (> {MAX_LINES}): split it "
        f"into modules of one job each, or give the reason in its docstring after "
        f"{LENGTH_REASON!r}"
    )
