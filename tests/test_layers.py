"""The layers of the house (docs/architecture.md): the import contract in pyproject.toml holds,
no module imports another in a circle, and every module of the project sits in a layer."""

import contextlib
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest
from importlinter.contracts.layers import LayersContract

ROOT = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
PACKAGES = CONFIG["root_packages"]
CONTRACT = next(c for c in CONFIG["contracts"] if c["type"] == "layers")


@pytest.fixture(scope="module")
def graph():
    sys.path.insert(0, str(ROOT))
    try:
        return grimp.build_graph(*PACKAGES, include_external_packages=False, cache_dir=None)
    finally:
        sys.path.remove(str(ROOT))


def layer_members():
    return [[m.strip() for m in layer.replace("|", ":").split(":")] for layer in CONTRACT["layers"]]


def check(graph):
    contract = LayersContract(
        name=CONTRACT["name"],
        session_options={"root_packages": PACKAGES},
        contract_options={"layers": CONTRACT["layers"]},
    )
    return contract.check(graph, verbose=False)


@contextlib.contextmanager
def one_more_import(graph, importer, imported):
    graph.add_import(importer=importer, imported=imported, line_number=1, line_contents=f"import {imported}")
    try:
        yield
    finally:
        graph.remove_import(importer=importer, imported=imported)


def cycles(graph) -> list:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def test_lint_imports_keeps_the_contract():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run(
        [str(lint), "--no-cache"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "1 kept, 0 broken" in done.stdout


#: circles allowed: none (the FMU writer sits below the FMUs that use it, and the export's
#: command line above them)
KNOWN_CYCLES = []


def test_no_module_imports_another_in_a_circle(graph):
    assert cycles(graph) == KNOWN_CYCLES


def test_every_module_sits_in_one_layer(graph):
    members = [m for layer in layer_members() for m in layer]
    assert len(members) == len(set(members))

    def layer_of(module):
        return [m for m in members if module == m or module.startswith(m + ".")]

    packages = {m for m in graph.modules if (ROOT / m.replace(".", "/") / "__init__.py").exists()}
    # a package's __init__ may gather its modules; every module proper sits in exactly one layer
    loose = sorted(m for m in graph.modules - packages if len(layer_of(m)) != 1)
    assert loose == [], "give each new module its layer in pyproject.toml's [tool.importlinter]"


def test_the_contract_breaks_on_an_upward_import_or_one_across_a_layer(graph):
    # the checks above would pass on a contract that forbids nothing: these imports must break it
    assert check(graph).kept
    for importer, imported in [
        ("symbolic.walker", "linsys.sweep"),  # the bottom using the core
        ("linsys.sweep", "linsys.commands"),  # the core using a command line
        ("linsys.cli", "linsys.rejection"),  # the helpers using the core
        ("fmu.cosimulation", "fmu.experiments"),  # the master using the experiments on it
    ]:
        with one_more_import(graph, importer, imported):
            assert not check(graph).kept, (importer, imported)
    assert check(graph).kept


def test_the_cycle_check_finds_a_circle(graph):
    with one_more_import(graph, "linsys.floquet", "linsys.sweep"):
        assert ["linsys.floquet", "linsys.sweep"] in cycles(graph)
