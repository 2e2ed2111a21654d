"""The packages stack one way: plant <- innerloop <- identification <- rpc; inside rpc the rooms
stack one way too (``RPC_ROOMS``).

Every import statement in the four packages is read from the source (module level and inside
functions alike): none may reach a package above its own, no module of rpc a room above its own,
and no two modules may import each other in a circle (module-level imports; a lazy import inside
a function still counts for the direction rules).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("plant", "innerloop", "identification", "rpc")
RANK = {name: k for k, name in enumerate(LAYERS)}


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, root: Path = ROOT, *, want_names: bool = False) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for every import statement of ``path``.

    ``want_names``: ``from a.b import c`` gives ``a.b.c`` (the name imported, which may be a module or
    an attribute of ``a.b``) instead of ``a.b``."""
    mod = _module_name(path, root)
    package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    tree = ast.parse(path.read_text(), filename=str(path))
    top_level = {id(node) for node in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
                # "from . import x": x may be a module of the package
                names = [f"{stem}.{a.name}" for a in node.names] if not node.module else [stem]
            else:
                names = [node.module or ""]
            if want_names and node.module:
                names = [f"{names[0]}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in RANK:
                out.append((name, node.lineno, id(node) in top_level))
    return out


def _sources() -> list[Path]:
    return sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py"))


def test_the_four_packages_exist() -> None:
    for layer in LAYERS:
        assert (ROOT / layer / "__init__.py").is_file(), layer
    assert len(_sources()) > 40


def _upward(paths: list[Path], root: Path = ROOT) -> list[str]:
    upward = []
    for path in paths:
        here = RANK[path.relative_to(root).parts[0]]
        for name, line, _ in _imports(path, root):
            if RANK[name.split(".")[0]] > here:
                upward.append(f"{path.relative_to(root)}:{line} imports {name}")
    return upward


def test_no_import_runs_back_up() -> None:
    upward = _upward(_sources())
    assert upward == [], "imports that run from a lower package up:\n" + "\n".join(upward)


def _resolve(name: str, modules: set[str]) -> str | None:
    """The module an imported name lives in (``a.b.c`` may be the attribute ``c`` of ``a.b``)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def test_no_circular_imports() -> None:
    modules = {_module_name(p): p for p in _sources()}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        for name, _, _top in _imports(path):
            target = _resolve(name, set(modules))
            if target is not None and target != mod:
                # a package's __init__ importing its own submodules is how a package is built,
                # not a circle; the submodules must not import the package back
                if mod and target.startswith(mod + ".") and path.name == "__init__.py":
                    continue
                graph[mod].add(target)
    cycles: list[list[str]] = []
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert cycles == [], "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("layer", LAYERS)
def test_each_package_imports_without_the_ones_above(layer: str) -> None:
    """Importing a package loads none of the packages above it."""
    import subprocess
    import sys

    above = [p for p in LAYERS if RANK[p] > RANK[layer]]
    code = (f"import sys, {layer}\n"
            f"bad = [m for m in sys.modules if m.split('.')[0] in {above!r}]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_checker_sees_an_upward_import(tmp_path: Path) -> None:
    """The checker itself: a lazy upward import inside a function, and a relative one, are found."""
    (tmp_path / "plant").mkdir()
    (tmp_path / "identification").mkdir()
    lazy = tmp_path / "plant" / "x.py"
    lazy.write_text("def f():\n    from rpc.io import read_frf\n    return read_frf\n")
    rel = tmp_path / "identification" / "y.py"
    rel.write_text("from ..rpc import io\nimport innerloop\n")
    found = _upward([lazy, rel], tmp_path)
    assert found == ["plant/x.py:2 imports rpc.io", "identification/y.py:1 imports rpc"]


#: the rooms inside rpc, bottom up: a module may import its own room and the rooms below it, never
#: one above (a top-level module of rpc is a room of its own; "" is rpc's own __init__, whose
#: names are its __version__ and the curated face; a face name counts as the room it lives in)
RPC_ROOMS = (
    ("", "_guard", "_json", "signals", "fatigue"),   # the version, checks before work, JSON values,
                                          # re-exports, rainflow and pseudo-damage
    ("io",),                              # file formats
    ("targets",),                         # target files read once, road targets made
    ("editing",),                         # fatigue-sensitive editing of targets (reads targets)
    ("identify",),                        # the rig's identification (reads targets)
    ("iteration",),                       # the drive iteration (identifies, reads targets)
    ("lab",),                             # drive files, the lab's rig through files
    ("campaigns", "bench"),               # many runs: pipeline, compare, paper, study; the benchmark
    ("cli",),                             # the rpc command
)
ROOM_RANK = {room: k for k, level in enumerate(RPC_ROOMS) for room in level}


def _face(root: Path = ROOT) -> dict[str, str]:
    """rpc's curated face (``_FACE`` in rpc/__init__.py): public name -> the module it lives in."""
    tree = ast.parse((root / "rpc" / "__init__.py").read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else (node.targets[0] if isinstance(node, ast.Assign) else None)
        if isinstance(target, ast.Name) and target.id == "_FACE":
            return ast.literal_eval(node.value)
    return {}


def _room_of_module(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root / "rpc").parts
    return "" if parts == ("__init__.py",) else parts[0].removesuffix(".py")


def _room_of_import(name: str, face: dict[str, str]) -> str:
    """The room an imported ``rpc...`` name lives in (``rpc.run_point`` the room of its home)."""
    parts = name.split(".")[1:]
    if not parts or parts[0] == "__version__":
        return ""
    if parts[0] in face and face[parts[0]].split(".")[0] == "rpc":
        return _room_of_import(face[parts[0]], face)
    if parts[0] in face:            # a face name of a package below rpc
        return ""
    return parts[0]


def _upward_rooms(paths: list[Path], root: Path = ROOT, face: dict[str, str] | None = None) -> list[str]:
    face = _face(root) if face is None else face
    upward = []
    for path in paths:
        here = _room_of_module(path, root)
        for name, line, _ in _imports(path, root, want_names=True):
            if name.split(".")[0] != "rpc":
                continue
            there = _room_of_import(name, face)
            if ROOM_RANK[there] > ROOM_RANK[here]:
                upward.append(f"{path.relative_to(root)}:{line} imports {name} (room {there} above {here or 'rpc'})")
    return upward


def _rpc_sources(root: Path = ROOT) -> list[Path]:
    return sorted((root / "rpc").rglob("*.py"))


def test_every_module_of_rpc_is_in_a_room() -> None:
    """A new top-level module or sub-package of rpc must be given its place in RPC_ROOMS."""
    rooms = {_room_of_module(p) for p in _rpc_sources()}
    assert rooms - set(ROOM_RANK) == set(), "modules of rpc in no room of RPC_ROOMS"
    assert set(ROOM_RANK) - rooms == set(), "rooms of RPC_ROOMS that no longer exist"
    for room in ("cli", "lab", "campaigns", "io", "iteration"):
        assert (ROOT / "rpc" / room / "__init__.py").is_file(), room


def test_no_import_runs_up_the_rooms_of_rpc() -> None:
    upward = _upward_rooms(_rpc_sources())
    assert upward == [], "imports that run from a lower room of rpc up:\n" + "\n".join(upward)


@pytest.mark.parametrize("room", [r for level in RPC_ROOMS for r in level if r])
def test_each_room_imports_without_the_ones_above(room: str) -> None:
    """Importing a room of rpc loads no module of a room above it."""
    import subprocess
    import sys

    above = sorted(r for r in ROOM_RANK if ROOM_RANK[r] > ROOM_RANK[room])
    code = (f"import sys, rpc.{room}\n"
            f"bad = [m for m in sys.modules if m.split('.')[0] == 'rpc' and len(m.split('.')) > 1 "
            f"and m.split('.')[1] in {above!r}]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_checker_sees_an_upward_room_import(tmp_path: Path) -> None:
    """The room checker itself: a lazy relative import of a room above, an absolute one, and a
    face name (``from rpc import run_compare``) counted as its home's room, are found; the
    version and imports of rooms below are not."""
    for room in ("io", "lab", "iteration"):
        (tmp_path / "rpc" / room).mkdir(parents=True)
    (tmp_path / "rpc" / "__init__.py").write_text('_FACE = {"run_compare": "rpc.campaigns.compare", '
                                                   '"TimeHistory": "plant.signals"}\n')
    lazy = tmp_path / "rpc" / "io" / "x.py"
    lazy.write_text("from .. import __version__\n"
                    "def f():\n    from ..campaigns.compare import run_compare\n    return run_compare\n")
    face = tmp_path / "rpc" / "lab" / "y.py"
    face.write_text("from rpc import run_compare, TimeHistory\nfrom ..iteration import iterate\n")
    absolute = tmp_path / "rpc" / "iteration" / "z.py"
    absolute.write_text("import rpc.lab.drivefile\nfrom rpc.io import read_frf\nfrom rpc.cli import main\n")
    found = _upward_rooms([lazy, face, absolute], tmp_path)
    assert found == ["rpc/io/x.py:3 imports rpc.campaigns.compare.run_compare (room campaigns above io)",
                     "rpc/lab/y.py:1 imports rpc.run_compare (room campaigns above lab)",
                     "rpc/iteration/z.py:1 imports rpc.lab.drivefile (room lab above iteration)",
                     "rpc/iteration/z.py:3 imports rpc.cli.main (room cli above iteration)"]


def test_rpc_offers_a_curated_face_that_loads_lazily() -> None:
    import subprocess
    import sys

    code = ("import sys, rpc.io\n"
            "assert 'innerloop' not in sys.modules\n"
            "import rpc\n"
            "from rpc import iterate, Target, read_target, identify_rig, run_point, ToolkitError\n"
            "from rpc.iteration import iterate as it2\n"
            "assert iterate is it2\n"
            "for name in rpc.__all__:\n"
            "    getattr(rpc, name)\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_every_toolkit_error_derives_from_the_base() -> None:
    import importlib

    from plant.errors import ToolkitError

    found = []
    for path in _sources():
        mod = importlib.import_module(_module_name(path))
        for name, obj in vars(mod).items():
            if (isinstance(obj, type) and issubclass(obj, Exception) and obj.__module__ == mod.__name__):
                found.append(obj)
                assert issubclass(obj, ToolkitError), f"{mod.__name__}.{name}"
    assert len(found) >= 10
