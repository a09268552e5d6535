"""The import structure of ARCHITECTURE.md: no import cycle in ``src/imurig`` (imports inside
functions counted), every module placed in a layer of the import-linter contract, and the model
modules knowing no io, live, viewer or commands module."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "imurig"
MODEL = ("recording", "raw", "skeleton", "animation", "mapping")
APPS_AND_IO = ("io", "live", "viewer", "commands")


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports. Every import statement counts,
    wherever it stands (module level, inside functions, under ``if``); ``from . import x``
    is an import of the submodule ``x`` when there is one. The implicit import of a parent
    package is not an edge: Python runs every parent before its child anyway."""
    files = {_module_name(f, package): f for f in package.rglob("*.py")}
    root = package.name

    def known(name: str) -> str | None:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, f in files.items():
        is_pkg = f.name == "__init__.py"
        deps: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"), str(f))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[:len(base) - node.level + 1]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                subs = [f"{src}.{a.name}" for a in node.names if f"{src}.{a.name}" in files]
                targets = subs if len(subs) == len(node.names) else [src] + subs
            else:
                continue
            for t in targets:
                if t == root or t.startswith(root + "."):
                    k = known(t)
                    if k and k != mod:
                        deps.add(k)
        graph[mod] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or None when the graph is acyclic."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    for start in sorted(graph):
        if state.get(start):
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, ()))))
    return None


def reach(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for d in graph.get(todo.pop(), ()):
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


def test_the_cycle_finder_counts_imports_inside_functions(tmp_path):
    toy = tmp_path / "toy"
    toy.mkdir()
    (toy / "__init__.py").write_text("")
    (toy / "a.py").write_text("def f():\n    from . import b\n    return b\n")
    (toy / "b.py").write_text("from .a import f\n")
    (toy / "c.py").write_text("from toy import a\n")
    graph = module_graph(toy)
    assert graph["toy.a"] == {"toy.b"} and graph["toy.c"] == {"toy.a"}
    assert find_cycle(graph) == ["toy.a", "toy.b", "toy.a"]
    (toy / "a.py").write_text("X = 1\n")
    assert find_cycle(module_graph(toy)) is None


def test_no_import_cycle_in_imurig():
    graph = module_graph(SRC)
    assert len(graph) > 40 and "imurig.io.xsens" in graph["imurig.io.xsens_raw"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle (imports inside functions count): " + " -> ".join(cycle)


@pytest.mark.parametrize("model", MODEL)
def test_the_model_imports_no_io_live_viewer_or_commands(model):
    """Not directly, not inside a function, not through another module."""
    graph = module_graph(SRC)
    bad = sorted(m for m in reach(graph, f"imurig.{model}")
                 if m.split(".")[1:2] and m.split(".")[1] in APPS_AND_IO)
    assert not bad, f"imurig.{model} reaches " + ", ".join(bad)


def test_every_module_sits_in_one_layer_of_the_contract():
    """A new module must be placed in a layer (pyproject.toml, ARCHITECTURE.md), else
    import-linter would not check it."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    contracts = config["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")
    assert layers["containers"] == ["imurig"]
    placed = [n.strip() for layer in layers["layers"] for n in layer.replace("|", ":").split(":")]
    tops = sorted({p.stem if p.is_file() else p.name for p in SRC.iterdir()
                   if (p.suffix == ".py" and p.stem != "__init__")
                   or (p.is_dir() and (p / "__init__.py").exists())})
    assert sorted(placed) == sorted(set(placed)), "a module is in two layers"
    assert sorted(placed) == tops


# --------------------------------------------------------------------------------------------
# ARCHITECTURE.md tells the truth

DOC = REPO / "ARCHITECTURE.md"
EXAMPLE = "io/quat1"  # the worked reader: a module the page shows, not one of the tree


def _code_names(text: str) -> list[str]:
    """The backticked names that spell a module of imurig and maybe an attribute:
    ``io/gltf.read_gltf_rig``, ``formats.Registry.claimants``, ``commands/outputs.py``."""
    import re

    out = []
    for tok in re.findall(r"`([A-Za-z_][\w./]*)`", text):
        name = tok.removeprefix("src/").removeprefix("imurig/").removesuffix(".py")
        name = name.removesuffix("/").removesuffix("/__init__")
        if name in ("", "__main__", "__init__", EXAMPLE) or name.startswith(("tests/", "docs/")):
            continue  # the package, the command line (importing it runs it), the example
        if "/" in tok or (SRC / f"{name.split('.')[0]}.py").exists() \
                or (SRC / name.split(".")[0] / "__init__.py").exists():
            out.append(name.replace("/", "."))
    return out


def test_the_names_in_architecture_md_exist():
    import importlib

    names = _code_names(DOC.read_text(encoding="utf-8"))
    assert len(names) > 40
    missing = []
    for name in names:
        parts = name.split(".")
        for k in range(len(parts), 0, -1):  # the longest prefix that is a module
            try:
                obj = importlib.import_module("imurig." + ".".join(parts[:k]))
                break
            except ModuleNotFoundError:
                continue
        else:
            missing.append(name)
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                missing.append(name)
                break
            obj = getattr(obj, attr)
    assert not missing, "ARCHITECTURE.md names what the code does not have: " + ", ".join(
        missing)


def test_the_worked_reader_of_architecture_md_reads(tmp_path, monkeypatch):
    """The example module, as written in the page, placed in imurig.io: read_recording reads
    its files and the error texts name it."""
    import importlib.util
    import re

    from imurig.formats import REGISTRY
    from imurig.recording import read_recording

    code = re.search(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S).group(1)
    (tmp_path / "quat1.py").write_text(code, encoding="utf-8")
    REGISTRY.ready()
    monkeypatch.setattr(REGISTRY, "_readers", list(REGISTRY._readers))
    spec = importlib.util.spec_from_file_location("imurig.io.quat1", tmp_path / "quat1.py")
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
    f = tmp_path / "take.q1"
    f.write_text("QUAT1 50\n1 0 0 0\n0 0 0 1\n0 1 0 0\n", encoding="utf-8")
    rec = read_recording(f)
    assert list(rec.sensors) == ["imu"] and rec.n_frames == 3 and rec.rate == pytest.approx(50.0)
    assert rec.q_GS[1, 0].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert "QUAT1 .q1 files" in REGISTRY.readers_text()


def test_the_layer_table_of_architecture_md_is_the_contract():
    import re

    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    layers = next(c for c in config["tool"]["importlinter"]["contracts"]
                  if c["type"] == "layers")["layers"]
    groups = [layers[0] + ":" + layers[1]] + layers[2:]  # apps, io, algorithms, model, math
    contract = [sorted(n.strip() for n in g.replace("|", ":").split(":")) for g in groups]
    rows = re.findall(r"^\| (apps|io|algorithms|model|math) \| (.*?) \|",
                      DOC.read_text(encoding="utf-8"), re.M)
    assert [r[0] for r in rows] == ["apps", "io", "algorithms", "model", "math"]
    doc = [sorted(n.rstrip("/") for n in re.findall(r"`([\w/]+)`", r[1])) for r in rows]
    assert doc == contract
