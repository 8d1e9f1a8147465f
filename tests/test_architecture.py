"""The house's floors, read from the source: every import in the package (module level, inside
a function, or under ``if TYPE_CHECKING:``: an import for a type is an arrow too) goes down the
layers or stays on its floor, the floors' rooms that are meant to be independent import nothing
of each other, and no module imports itself round a circle. docs/architecture.md draws the same
picture.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "antmorph"

LAYERS = [
    # `python -m antmorph`; the package's own names (`antmorph.open`, ...), loaded on first use
    ["antmorph.__main__", "antmorph"],
    ["antmorph.cli"],  # the command line: it may import everything below
    ["antmorph.dashboard"],  # the read-only web view, served by `antmorph dashboard`
    ["antmorph.api"],  # the library face: what the commands do, from Python
    ["antmorph.study"],  # the whole experiment as a stored plan
    ["antmorph.report"],  # Table 1, statistics, figures
    ["antmorph.render", "antmorph.verify"],  # videos and filmstrips; replaying a stored run
    ["antmorph.evolution"],  # the core pipeline: config, ES, episodes, the training loop
    # the parts the pipeline is built from, independent of each other
    ["antmorph.env", "antmorph.policies", "antmorph.store", "antmorph.exec"],
    # whole files, each made the result at a safe point
    ["antmorph.atomic"],
    # the ground: text, processes, the version, the GL choice, the Gymnasium id, the ant's
    # observation and action sizes, an interrupt kept for a safe point
    [
        "antmorph.ant",
        "antmorph.interrupts",
        "antmorph.text",
        "antmorph.processes",
        "antmorph.version",
        "antmorph.mujoco_gl",
        "antmorph.registration",
        "antmorph.state_formats",
    ],
    # beneath everything: what antmorph raises on purpose, told apart from a bug
    ["antmorph.errors"],
]
"""Top to bottom. A module may import its own room, any room of a lower floor, and, on its own
floor, no other room (the rooms of a floor are independent). ``antmorph`` names the package's
``__init__`` only, not everything under it."""


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def room(module: str) -> tuple[int, str]:
    """(floor, room) of a module: the longest room name it falls under."""
    best = None
    for floor, rooms in enumerate(LAYERS):
        for name in rooms:
            inside = module == name or (name != "antmorph" and module.startswith(name + "."))
            if inside and (best is None or len(name) > len(best[1])):
                best = (floor, name)
    assert best is not None, f"{module} is on no floor: add it to LAYERS"
    return best


def imports(module: str) -> set[str]:
    """The antmorph modules ``module`` imports, for a type or at run time (``from P import m``
    of a submodule counts as importing ``P.m``)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "antmorph")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] != "antmorph":
                continue
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                found.add(submodule if submodule in MODULES else source)
    return {m for m in found if m != module}


def test_every_import_goes_down_the_floors_or_stays_in_its_room():
    wrong = []
    for module in sorted(MODULES):
        floor, here = room(module)
        for target in sorted(imports(module)):
            if target not in MODULES:
                wrong.append(f"{module} imports {target}, which does not exist")
                continue
            their_floor, there = room(target)
            if their_floor < floor or (their_floor == floor and there != here):
                wrong.append(f"{module} ({here}) imports {target} ({there})")
    assert not wrong, "\n".join(wrong)


def test_no_module_imports_itself_round_a_circle():
    """A package's own __init__ re-exporting its modules is not a circle (the import system
    loads the module first); every other loop is."""
    graph = {}
    for module in MODULES:
        graph[module] = {
            target
            for target in imports(module)
            if target in MODULES
            and not (module.startswith(target + ".") and MODULES[target].name == "__init__.py")
        }
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as error:
        # graphlib lists each module before one that imports it: reversed, each imports the next
        circle = " imports ".join(reversed(error.args[1]))
        raise AssertionError(f"import circle: {circle}") from None


def test_the_floors_cover_the_package():
    assert all(room(module) for module in MODULES)


def test_no_module_imports_another_modules_private_names():
    """A leading underscore says "this module's own": a name another module needs is public
    (issue 36 found loop._merge, store.runs._check_name and four more imported across)."""
    wrong = []
    for module, path in sorted(MODULES.items()):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("antmorph"):
                names = [a.name for a in node.names]
                private = [n for n in names if n.startswith("_") and not n.startswith("__")]
                if private and node.module != module:
                    wrong.append(f"{module} imports {', '.join(private)} from {node.module}")
    assert not wrong, "\n".join(wrong)
