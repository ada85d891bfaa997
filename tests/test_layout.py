"""The folder tree is the data flow: config -> fe -> aero -> control -> fmi, study and cli
on top.  Checked from the imports themselves (every ``import`` and ``from ... import`` of
every module of builder/, at any depth, lazy ones inside functions included): a module
imports only from its own stage and the stages before it.  The FMU runtimes in fmu_src/
import only the standard library, numpy and pythonfmu."""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("config", "fe", "aero", "control", "fmi", "study", "cli")
"""in data-flow order; builder.errors and builder/__init__ belong to the first stage"""


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _stage(module: str) -> int:
    parts = module.split(".")
    if parts[0] != "builder" or len(parts) == 1 or parts[1] in ("errors", "_aliases"):
        return 0
    return STAGES.index(parts[1])


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in the file."""
    module = _module(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for a in node.names:                 # from a package import a submodule, or a name
                sub = ROOT.joinpath(*f"{target}.{a.name}".split("."))
                is_module = sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file()
                out.append((node.lineno, f"{target}.{a.name}" if is_module else target))
    return out


BUILDER = sorted((ROOT / "builder").rglob("*.py"))


def test_every_module_is_in_a_stage():
    for path in BUILDER:
        parts = _module(path).split(".")
        assert len(parts) == 1 or parts[1] in STAGES + ("errors", "_aliases"), path


@pytest.mark.parametrize("path", BUILDER, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_a_later_stage(path):
    here = _stage(_module(path))
    late = [(line, target) for line, target in _imports(path)
            if target.split(".")[0] == "builder" and _stage(target) > here]
    assert not late, f"{path.relative_to(ROOT)} (stage {STAGES[here]}) imports " + ", ".join(
        f"{t} (stage {STAGES[_stage(t)]}, line {line})" for line, t in late)


def test_the_check_sees_an_upward_import(monkeypatch):
    """The check itself: a lazy relative import of a later stage inside a function is found."""
    bad = ROOT / "builder" / "fe" / "_upward_probe.py"
    src = "def f():\n    from ..fmi.build import build\n    return build\n"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: src if self == bad else Path.read_bytes(self).decode())
    imports = _imports(bad)
    assert imports == [(2, "builder.fmi.build")] and _stage(imports[0][1]) > _stage(_module(bad))


def test_each_stage_says_its_part_of_the_data_flow():
    for stage in STAGES[:-1]:
        doc = ast.get_docstring(ast.parse((ROOT / "builder" / stage / "__init__.py").read_text()))
        assert doc and "Data flow" in doc, stage


STDLIB = set(sys.stdlib_module_names)


@pytest.mark.parametrize("path", sorted((ROOT / "fmu_src").glob("*.py")), ids=lambda p: p.name)
def test_python_runtimes_import_the_standard_library_numpy_and_pythonfmu_only(path):
    ours = {p.stem for p in (ROOT / "fmu_src").glob("*.py")} | {"fmu_src"}
    for line, target in _imports(path):
        top = target.split(".")[0]
        assert top in STDLIB | {"numpy", "pythonfmu"} | ours, f"{path.name}:{line} imports {target}"


MAX_MODULE_LINES = 750
"""Issue "The main job fast again", item 5: a module of builder/ above this is split along
its concerns (builder/control/design.py was 1,008 lines: its report went to report.py)."""


@pytest.mark.parametrize("path", BUILDER, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_longer_than_the_limit(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)}: {n} lines; at most {MAX_MODULE_LINES}"
