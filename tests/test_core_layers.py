"""The layers: core and rig reading never import Blender, imports go one way, no circles."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "relaxed_hand_addon"
BPY_FREE = ("relaxed_hand_addon.core", "relaxed_hand_addon.rig")

GUARD = r"""
import importlib, importlib.abc, pkgutil, sys
class NoBlender(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bpy", "mathutils", "bmesh", "bpy_extras", "gpu"):
            raise ImportError("core imported " + name)
        return None
sys.meta_path.insert(0, NoBlender())
names = []
for top in PACKAGES:
    pkg = importlib.import_module(top)
    names += [top] + [m.name for m in pkgutil.walk_packages(pkg.__path__, top + ".")]
for n in names:
    importlib.import_module(n)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("bpy", "mathutils"))
assert not loaded, loaded
print(len(names))
"""


def _guard(packages):
    return f"PACKAGES = {list(packages)!r}\n" + GUARD


def test_core_and_rig_modules_import_without_blender():
    out = subprocess.run([sys.executable, "-c", _guard(BPY_FREE)], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) >= 25  # every core and rig module was imported


def test_guard_catches_a_blender_import(tmp_path):
    # The guard itself must fail on a module that imports bpy, also one level down.
    pkg = tmp_path / "fake_pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "reader.py").write_text("import numpy\nimport mathutils\n")
    out = subprocess.run([sys.executable, "-c", _guard(["fake_pkg"])], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode != 0 and "core imported mathutils" in out.stderr


def test_bpy_free_sources_have_no_blender_import_statement():
    for sub in ("core", "rig"):
        for path in (PACKAGE / sub).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    tops = [a.name.split(".")[0] for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    tops = [(node.module or "").split(".")[0]]
                else:
                    continue
                assert not set(tops) & {"bpy", "mathutils", "bmesh", "bpy_extras", "gpu"}, (path, node.lineno)


# --- the import graph, read with ast ----------------------------------------------------


def modules_of(root):
    """{dotted module name: path} of a package folder (a package is its __init__)."""
    mods = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def import_graph(root):
    """{module: set of the package's modules it imports}, at any depth of the file (an
    import inside a function is still a dependency).  ``from . import x`` names module x
    where x is one, else the package it comes from."""
    mods = modules_of(root)
    graph = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t in mods and t != name}
        graph[name] = edges
    return graph


def cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    graph = import_graph(PACKAGE)
    assert len(graph) >= 40 and sum(map(len, graph.values())) > 80  # the graph was read
    assert cycles(graph) == []


def test_circle_check_catches_circles(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "inner").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "inner" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .inner import b\n")
    (pkg / "inner" / "b.py").write_text("def f():\n    from ..c import g\n")  # a lazy import counts
    (pkg / "c.py").write_text("from . import a\n")
    (pkg / "d.py").write_text("from .inner.b import f\n")
    graph = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.inner.b"} and graph["pkg.d"] == {"pkg.inner.b"}
    assert cycles(graph) == [["pkg.a", "pkg.c", "pkg.inner.b"]]


LAYER_MAY_IMPORT = {
    "relaxed_hand_addon.core": ("relaxed_hand_addon.core",),
    "relaxed_hand_addon.rig": ("relaxed_hand_addon.rig", "relaxed_hand_addon.core"),
    "relaxed_hand_addon.blender": ("relaxed_hand_addon.blender", "relaxed_hand_addon.rig", "relaxed_hand_addon.core",
                                   "relaxed_hand_addon.version"),
}


def test_imports_go_one_way_down_the_layers():
    graph = import_graph(PACKAGE)
    for module, edges in graph.items():
        for layer, allowed in LAYER_MAY_IMPORT.items():
            if module == layer or module.startswith(layer + "."):
                bad = [e for e in edges if not any(e == a or e.startswith(a + ".") for a in allowed)]
                assert not bad, (module, bad)


# Above the Blender package: the scripting API on it, the command line on top; the batch runner
# and the progress display hold no Blender at all (bake-many's parent process never imports bpy).
TOP_MAY_IMPORT = {
    "relaxed_hand_addon.version": (),
    "relaxed_hand_addon.progress": (),
    "relaxed_hand_addon.batch": ("relaxed_hand_addon.version",),
    "relaxed_hand_addon.api": ("relaxed_hand_addon.blender", "relaxed_hand_addon.rig", "relaxed_hand_addon.core",
                               "relaxed_hand_addon.progress", "relaxed_hand_addon.version"),
}


def test_the_top_modules_keep_their_layers():
    graph = import_graph(PACKAGE)
    for module, allowed in TOP_MAY_IMPORT.items():
        assert module in graph, module
        bad = [e for e in graph[module] if not any(e == a or e.startswith(a + ".") for a in allowed)]
        assert not bad, (module, bad)
    # The command line may use everything; nothing below it imports it.
    for module, edges in graph.items():
        if module not in ("relaxed_hand_addon", "relaxed_hand_addon.cli", "relaxed_hand_addon.__main__"):
            assert "relaxed_hand_addon.cli" not in edges, module


def test_batch_and_progress_import_no_blender():
    code = GUARD.split("names = []")[0] + (
        "import relaxed_hand_addon.batch, relaxed_hand_addon.progress\n"
        "assert not [m for m in sys.modules if m.split('.')[0] in ('bpy', 'mathutils')]\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


# The Blender package's module-level mutable state: the session registry and registration's own.
MUTABLE_ALLOWED = {("relaxed_hand_addon.blender.session", "SESSION"), ("relaxed_hand_addon.blender", "_CLI")}
_MUTABLE_CALLS = {"dict", "list", "set", "defaultdict", "OrderedDict", "count", "Session", "WeakKeyDictionary",
                  "WeakValueDictionary", "deque"}


def module_level_mutables(package):
    """(module, name) of every module-level assignment of a mutable container (a list, dict or
    set display or comprehension, or a call that makes one) in ``package``; ``__all__`` aside."""
    root = package.parent
    out = set()
    for path in package.rglob("*.py"):
        module = ".".join(path.relative_to(root).with_suffix("").parts)
        module = module[: -len(".__init__")] if module.endswith(".__init__") else module
        for node in ast.parse(path.read_text()).body:
            if not isinstance(node, (ast.Assign, ast.AnnAssign)) or node.value is None:
                continue
            value = node.value
            mutable = isinstance(value, (ast.List, ast.Dict, ast.Set, ast.ListComp, ast.DictComp, ast.SetComp))
            if isinstance(value, ast.Call):
                fn = value.func
                mutable = (fn.id if isinstance(fn, ast.Name) else getattr(fn, "attr", "")) in _MUTABLE_CALLS
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if mutable and isinstance(t, ast.Name) and t.id != "__all__":
                    out.add((module, t.id))
    return out


def test_the_blender_package_keeps_state_only_in_the_registry_and_registration():
    found = {(f"{PACKAGE.name}.{m}", n) for m, n in module_level_mutables(PACKAGE / "blender")}
    assert found == MUTABLE_ALLOWED, sorted(found ^ MUTABLE_ALLOWED)


def test_the_mutable_state_check_catches_module_caches(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("_CLI = []\n__all__ = ['x']\n")
    (pkg / "cache.py").write_text("import itertools\n_HANDS = {}\n_N = itertools.count()\nLIMIT = 3\nNAMES = ('a',)\n")
    assert module_level_mutables(pkg) == {("pkg", "_CLI"), ("pkg.cache", "_HANDS"), ("pkg.cache", "_N")}


def test_the_default_path_imports_none_of_the_paper_fold_machinery():
    """Building, looking up and simulating the physiological hand (the default) never imports
    core.folds: the paper's fold tracking is a wing of its own."""
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from relaxed_hand_addon import core\n"
        "hand = core.tune(core.default_hand('right'))\n"
        "km = core.sample(hand, rotation_step_deg=10)\n"
        "km.lookup(0.3, 1.0); km.lookup_many(np.zeros(3), np.zeros(3)); core.steady_state(hand, 0.2, 0.3)\n"
        "core.model_from_bytes(km.to_bytes())\n"
        "t = np.arange(5) / 24.0; q = np.tile([1.0, 0, 0, 0], (5, 1))\n"
        "core.simulate(hand, t, np.zeros((5, 3)), q)\n"
        "print(sorted(m for m in sys.modules if m.startswith('relaxed_hand_addon.core.folds')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_features_keep_to_themselves():
    """The bake and the build import nothing of the live mode, and what the features share
    imports none of them: a feature reaches another only through the session registry."""
    graph = import_graph(PACKAGE)
    features = {f"relaxed_hand_addon.blender.{f}" for f in ("build", "bake", "live")}
    for module, edges in graph.items():
        for feature in features:
            if module == feature or module.startswith(feature + "."):
                others = [e for e in edges for o in features - {feature} if e == o or e.startswith(o + ".")]
                assert not others, (module, others)
        if module.startswith("relaxed_hand_addon.blender.common") or module == "relaxed_hand_addon.blender.session":
            assert not [e for e in edges if any(e == f or e.startswith(f + ".") for f in features)], module
