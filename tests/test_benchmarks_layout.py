"""benchmarks/ as a user finds it: every benchmark path the docs name exists, every script there has a
command line, and the scripts import one another through the `benchmarks` package, never by a bare name
that another folder's script of the same name would shadow. Text and `ast` only (no script is run)."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
HELPERS = {"train_chunks.py", "croprow/shared.py"}  # imported by the scripts, not run on their own
PATH = re.compile(r"benchmarks/[A-Za-z0-9_/]+\.py\b")
MODULE = re.compile(r"\bbenchmarks(?:\.[A-Za-z_]\w*)+")


def _docs() -> list[Path]:
    """The files that tell a user which benchmark to run."""
    files = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "Makefile", BENCH / "README.md",
             BENCH / "gpu_run.sh", *sorted((ROOT / "docs").rglob("*.md")),
             *sorted((BENCH / "results").rglob("*.md")), *sorted((ROOT / "examples").glob("*.ipynb"))]
    return [f for f in files if f.exists()]


def _scripts() -> list[Path]:
    """Every benchmark script and helper outside studies/ (paths relative to benchmarks/)."""
    return sorted(p.relative_to(BENCH) for p in BENCH.rglob("*.py")
                  if p.name != "__init__.py" and "studies" not in p.parts and "results" not in p.parts)


def test_every_named_benchmark_path_exists():
    stale = []
    for f in _docs():
        for n, line in enumerate(f.read_text().splitlines(), 1):
            stale += [f"{f.relative_to(ROOT)}:{n}: {m}" for m in PATH.findall(line) if not (ROOT / m).is_file()]
            for m in MODULE.findall(line):
                parts = m.split(".")
                if parts[-1] in ("md", "py", "sh"):
                    continue  # a file name such as benchmarks.md
                if not any((ROOT / Path(*parts[:k])).with_suffix(".py").is_file() for k in range(2, len(parts) + 1)):
                    stale.append(f"{f.relative_to(ROOT)}:{n}: {m}")
    assert not stale, "benchmark paths that do not exist:\n" + "\n".join(stale)


def test_benchmarks_readme_lists_every_script_and_only_real_ones():
    text = (BENCH / "README.md").read_text()
    named = set(re.findall(r"`([A-Za-z0-9_/]+\.py)`", text))
    missing = [str(p) for p in _scripts() if str(p) not in named]
    assert not missing, f"benchmarks/README.md does not list {missing}"
    unknown = [n for n in named if not ((BENCH / n).is_file() or (BENCH / "studies" / n).is_file())]
    assert not unknown, f"benchmarks/README.md names scripts that do not exist: {unknown}"


def test_every_folder_is_a_package():
    folders = [BENCH, *(p for p in BENCH.iterdir() if p.is_dir() and any(p.glob("*.py")))]
    assert len(folders) >= 7  # benchmarks/ and cartpole, croprow, greenhouse, aircraft, walker, studies
    assert [str(p) for p in folders if not (p / "__init__.py").is_file()] == []


def _is_main_guard(node: ast.AST) -> bool:
    if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare):
        return False
    names = [node.test.left, *node.test.comparators]
    return any(isinstance(x, ast.Name) and x.id == "__name__" for x in names) and any(
        isinstance(x, ast.Constant) and x.value == "__main__" for x in names)


@pytest.mark.parametrize("rel", [str(p) for p in _scripts()])
def test_script_has_a_command_line_and_imports_through_the_package(rel):
    tree = ast.parse((BENCH / rel).read_text(), filename=rel)
    # A bare `import throughput` resolves to whichever folder is first on sys.path: refuse any bare name
    # that is also a benchmark module's name.
    stems = {p.stem for p in BENCH.rglob("*.py")} - {"__init__"}
    bare = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names if a.name in stems]
    bare += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0
             and n.module in stems]
    assert not bare, f"{rel} imports {bare} by a bare name; use benchmarks.<folder>.<module>"
    has_main = any(_is_main_guard(n) for n in tree.body)
    parsers = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
               and getattr(n.func, "attr", getattr(n.func, "id", None)) == "ArgumentParser"]
    if rel in HELPERS:
        assert not has_main, f"{rel} is a shared helper and should not run on its own"
    else:
        assert has_main and parsers, f"{rel}: no `if __name__ == \"__main__\"` with an argparse parser (--help)"
