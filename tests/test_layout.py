"""The import rule of ../shared/DESIGN.md (and docs/layout.md), read from the code's own imports.

Every ``import``/``from ... import`` of our packages in every module, at the top or inside a function,
is an edge. The packages' floors:

- ``labels``, ``render``: import nothing of ours;
- ``sim``: ``labels``;
- ``scenegen``'s lower floor (records and files): ``labels``, ``render`` and the lower floor;
- ``viewer``: ``labels`` and ``scenegen``'s lower floor (it reads records, computes no labels);
- ``scenegen.app``, the application (its own folder, the top floor): anything;
- the old paths of the application's modules (``scenegen.cli`` and the rest, forwarded for one release):
  nothing but ``scenegen._moved``, which imports nothing of ours at its top.

No module reaches itself through these edges (no import cycles, lazy imports included).
"""

import ast
import importlib
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("labels", "render", "sim", "scenegen", "viewer")
LOWER = {"scenegen", "scenegen.errors", "scenegen.assets", "scenegen.demo", "scenegen.sources", "scenegen.support",
         "scenegen.placement", "scenegen.interior", "scenegen.scene", "scenegen.scene_io", "scenegen.view_files",
         "scenegen.dataset_files"}
APP_MODULES = ("pipeline", "calibrate", "labelling", "seeds", "dataset", "views", "cgn", "stats", "executors", "cli")
UPPER = {"scenegen.app"} | {f"scenegen.app.{m}" for m in APP_MODULES}
#: the old paths, each a module that only forwards to its new home
FORWARDS = {f"scenegen.{m}" for m in APP_MODULES} | {"scenegen._moved"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = (pkg, *f.relative_to(ROOT / pkg).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _edges(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the modules of ours it imports (a package import resolves to the module if there is one)."""
    edges = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # `from pkg import x`: the submodule pkg.x where x is one, else the module pkg itself
                mods = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module for a in node.names]
            else:
                continue
            targets.update(m for m in mods if m.split(".")[0] in PACKAGES)
        targets.discard(name)
        edges[name] = {t for t in targets if t in modules}
    return edges


def test_every_scenegen_module_has_a_floor():
    scenegen = {m for m in _modules() if m.split(".")[0] == "scenegen"}
    placed = LOWER | UPPER | FORWARDS
    assert scenegen == placed, f"unplaced: {sorted(scenegen - placed)}, gone: {sorted(placed - scenegen)}"


def test_old_paths_only_forward():
    """Each old path of an application module is the forwarder and nothing else: importing it warns and
    gives the very module at the new path."""
    for old in sorted(FORWARDS - {"scenegen._moved"}):
        before = sys.modules.pop(old, None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module(old)
        assert mod is importlib.import_module(old.replace("scenegen.", "scenegen.app.", 1)), old
        assert any(issubclass(w.category, DeprecationWarning) and "scenegen.app." in str(w.message) for w in caught), old
        if before is not None:
            sys.modules[old] = before


def test_the_import_rule():
    edges = _edges(_modules())
    allowed = {
        "labels": lambda t: t.startswith("labels"),
        "render": lambda t: t.startswith("render"),
        "sim": lambda t: t.split(".")[0] in ("sim", "labels"),
        "viewer": lambda t: t.split(".")[0] in ("viewer", "labels") or t in LOWER,
    }
    bad = []
    for m, targets in edges.items():
        pkg = m.split(".")[0]
        if m in FORWARDS:
            ok = lambda t: t == "scenegen._moved"  # noqa: E731
        elif pkg == "scenegen":
            ok = (lambda t: True) if m in UPPER else (lambda t: t.split(".")[0] in ("labels", "render") or t in LOWER)
        else:
            ok = allowed[pkg]
        bad += [f"{m} -> {t}" for t in sorted(targets) if not ok(t)]
    assert not bad, "imports against the rule:\n" + "\n".join(bad)


def test_no_import_cycles():
    edges = _edges(_modules())
    state, cycles = {}, []

    def visit(m, path):
        state[m] = 1
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                cycles.append(" -> ".join(path[path.index(t):] + [t]) if t in path else f"{m} -> {t}")
            elif t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)
