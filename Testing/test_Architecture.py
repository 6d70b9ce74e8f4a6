"""The layers of the library, as its folders show them (README, "Architecture"): each module imports only
modules of its own layer or below, there is no import cycle, and the front ends sit on the library, never on
each other. Every import counts, also those inside functions."""

import ast
from pathlib import Path

import pytest

MODULE_DIR = Path(__file__).resolve().parents[1] / "CurvedSections"
LIBRARY = "CurvedSectionsLib"
FRONT_ENDS = ("CurvedSectionsGui", "CurvedSectionsWeb")

# Bottom up. A module may import modules of a lower or equal rank. Top-level modules of the library are named
# by their file name, subpackages by their folder.
LAYER_RANKS = {
    "Errors": 0, "Request": 0, "AutoUpdate": 0,
    "compute": 1,
    "geometry": 2,
    "sampling": 3,
    "Phantom": 4, "mrml": 4,
    "files": 5,
    "segmentation": 6,
    "SectionResults": 7, "OutputNodes": 7, "Logic": 7, "CrossSectionLogic": 7,
    "views": 8, "Warmup": 8,
    "cli": 9,
}


def layerOf(moduleName):
    """The layer key of a dotted module name inside the library ("geometry" for CurvedSectionsLib.geometry.X)."""
    parts = moduleName.split(".")
    return parts[1] if len(parts) > 1 else None


def moduleName(path):
    return ".".join(path.relative_to(MODULE_DIR).with_suffix("").parts).removesuffix(".__init__")


def importsOf(path):
    """Every module a file imports (absolute dotted names; relative imports resolved), at any depth."""
    name = moduleName(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


def projectFiles(top):
    return sorted(p for p in (MODULE_DIR / top).rglob("*.py") if "__pycache__" not in p.parts)


def libraryGraph():
    modules = {moduleName(p): p for p in projectFiles(LIBRARY)}
    return {name: {m for m in importsOf(path) if m in modules and m != name} for name, path in modules.items()}


def test_every_library_folder_and_top_level_module_has_a_layer():
    unknown = {layerOf(name) for name in libraryGraph()} - set(LAYER_RANKS) - {None}
    assert not unknown, f"give these a rank in LAYER_RANKS (and the README's architecture section): {sorted(unknown)}"


def test_no_library_module_imports_one_of_a_higher_layer():
    wrong = []
    for name, imported in libraryGraph().items():
        if layerOf(name) is None:
            continue
        for other in imported:
            if layerOf(other) is not None and LAYER_RANKS[layerOf(other)] > LAYER_RANKS[layerOf(name)]:
                wrong.append(f"{name} imports {other}")
    assert not wrong, "\n".join(sorted(wrong))


def test_there_is_no_import_cycle_in_the_library():
    graph = libraryGraph()
    state = {}
    cycles = []

    def visit(node, stack):
        state[node] = "open"
        for other in sorted(graph[node]):
            if state.get(other) == "open":
                cycles.append(" -> ".join(stack[stack.index(other):] + [other]))
            elif other not in state:
                visit(other, stack + [other])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "\n".join(cycles)


@pytest.mark.parametrize("frontEnd", FRONT_ENDS)
def test_a_front_end_imports_the_library_and_no_other_front_end(frontEnd):
    others = [f for f in FRONT_ENDS if f != frontEnd]
    wrong = [f"{moduleName(path)} imports {m}" for path in projectFiles(frontEnd) for m in importsOf(path)
             if m.split(".")[0] in others]
    assert not wrong, "\n".join(wrong)


def test_the_library_imports_no_front_end_but_the_launcher_of_the_web_page():
    """`curved-sections web` starts the page: the command line's one way into CurvedSectionsWeb, imported only
    when that command runs."""
    wrong = []
    for path in projectFiles(LIBRARY):
        for m in importsOf(path):
            top = m.split(".")[0]
            if top in FRONT_ENDS and not (top == "CurvedSectionsWeb" and moduleName(path).startswith(f"{LIBRARY}.cli")):
                wrong.append(f"{moduleName(path)} imports {m}")
    assert not wrong, "\n".join(wrong)


MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80
# A function may be longer where a comment line right above it or a line at its top says why, starting with this.
LONG_FUNCTION_MARK = "# Long:"


def sourceFiles():
    return [p for top in (LIBRARY, *FRONT_ENDS) for p in projectFiles(top)] + [MODULE_DIR / "CurvedSections.py"]


def test_no_source_file_is_over_the_size_limit():
    large = [f"{p.relative_to(MODULE_DIR)}: {p.read_text(encoding='utf-8').count(chr(10))} lines" for p in sourceFiles()
             if p.read_text(encoding="utf-8").count("\n") > MAX_FILE_LINES]
    assert not large, f"split these by role (at most {MAX_FILE_LINES} lines):\n" + "\n".join(large)


def test_no_function_is_over_the_size_limit_unless_it_says_why():
    long = []
    for path in sourceFiles():
        lines = path.read_text(encoding="utf-8").split("\n")
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                first = min([node.lineno] + [d.lineno for d in node.decorator_list])
                around = lines[max(0, first - 3):first - 1] + lines[node.lineno:node.lineno + 3]
                if length > MAX_FUNCTION_LINES and not any(line.strip().startswith(LONG_FUNCTION_MARK) for line in around):
                    long.append(f"{path.relative_to(MODULE_DIR)}:{node.lineno} {node.name}: {length} lines")
    assert not long, (f"split these (at most {MAX_FUNCTION_LINES} lines), or say why above them in a line "
                      f"starting with {LONG_FUNCTION_MARK!r}:\n" + "\n".join(long))
