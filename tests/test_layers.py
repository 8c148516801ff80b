"""The one-way stage order, read from the code: every ``import`` of a ``signvla`` module, at
module level or inside a function, goes to a foundation module, the importer's own stage or an
earlier one; and no two modules import each other, directly or round a longer circle.

The order is written once, here (docs/architecture.md draws it). A module that needs something
from a later stage means the code sits in the wrong place: move it up to the layer that joins
both (``rollout`` joins policy and sim, ``app`` joins the sign side and the robot side), or pass
the piece in as an argument (a hook) from there.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "signvla"

# importable from anywhere: no stage logic, no imports of stages
FOUNDATION = ("signvla", "signvla.errors", "signvla._optional", "signvla.console", "signvla.files",
              "signvla.argtypes", "signvla.procs")
# earlier first; a module may import its own stage and earlier ones
STAGES = ("vocab", "sources", "landmarks", "features", "data", "recognition", "stream", "language",
          "policy", "sim", "rollout", "app", "doctor", "cli")


def module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path, modules: dict[str, Path], src: Path = SRC) -> set[str]:
    """Every signvla module ``path`` imports (``from signvla.x import y`` counts as
    ``signvla.x.y`` when that is a module, else as ``signvla.x``)."""
    name = module_name(path, src)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "signvla")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "signvla":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in modules else target)
    return out


def modules_of(src: Path = SRC) -> dict[str, Path]:
    return {module_name(p, src): p for p in src.rglob("*.py")}


MODULES = modules_of()


def stage_of(module: str) -> str | None:
    if module in FOUNDATION:
        return None
    return module.split(".")[1]


def graph(src: Path = SRC) -> dict[str, set[str]]:
    mods = modules_of(src)
    return {m: {t for t in imports_of(p, mods, src) if t != m} for m, p in mods.items()}


def backward_imports(src: Path = SRC) -> list[str]:
    mods = modules_of(src)
    bad = []
    for m, targets in graph(src).items():
        sm = stage_of(m)
        for t in targets:
            st = stage_of(t)
            if st is None:
                continue
            if t not in mods:
                bad.append(f"{m} imports {t}, which does not exist")
            elif sm is None:
                bad.append(f"foundation module {m} imports stage module {t}")
            elif STAGES.index(st) > STAGES.index(sm):
                bad.append(f"{m} ({sm}) imports {t} ({st}), a later stage")
    return sorted(bad)


def import_cycles(src: Path = SRC) -> list[list[str]]:
    """Strongly connected components of the module graph with more than one module (Tarjan),
    leaving out a package ``__init__`` that re-exports its own submodules."""
    g = graph(src)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g.get(v, ())):
            if w not in g:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return cycles


def test_every_module_belongs_to_a_known_stage():
    unknown = sorted(m for m in MODULES if stage_of(m) is not None and stage_of(m) not in STAGES)
    assert not unknown, f"modules outside the stage order {STAGES}: {unknown}"


def test_imports_go_to_earlier_stages_only():
    bad = backward_imports()
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    cycles = import_cycles()
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_checker_catches_a_backward_import_and_a_cycle(tmp_path):
    """The rules are not vacuous: in a small fake tree, a backward import and a two-module
    circle are reported, and the allowed directions are not."""
    root = tmp_path / "signvla"
    for rel, text in {
        "__init__.py": "",
        "errors.py": "",
        "policy/__init__.py": "",
        "policy/base.py": "from signvla.errors import x\n",
        "policy/bad.py": "def f():\n    from signvla.sim.env import E\n",
        "sim/__init__.py": "",
        "sim/env.py": "from signvla.policy.base import P\nfrom signvla.sim import loop\n",
        "sim/loop.py": "import signvla.sim.env\n",
    }.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    assert backward_imports(root) == ["signvla.policy.bad (policy) imports signvla.sim.env (sim), "
                                      "a later stage"]
    assert import_cycles(root) == [["signvla.sim.env", "signvla.sim.loop"]]
