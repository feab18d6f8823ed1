"""The repositories are the store's only door (DESIGN.md, "Database"): they return models,
never the stored documents, and no code outside the storage layer holds a pymongo
collection or database. Read from the source, as ``tests/test_layering.py`` reads imports."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
#: the code that may hold pymongo collections and databases: the repositories, the job
#: queue's own store, the connection and its set-up, the migrations, and the benchmarks
#: that fill a database directly (bench/scale.py: 100,000 segments in seconds)
STORAGE = ("service/store/", "service/queue/", "service/db.py", "service/embedded.py",
           "service/bootstrap.py", "migrations/", "bench/")  # fmt: skip
HANDLES = ("pymongo.collection", "pymongo.database", "pymongo.MongoClient", "pymongo.mongo_client")


def _repository_returns() -> list[tuple[str, str, str]]:
    """(file, Class.method, its return annotation) of every public repository method."""
    out = []
    for path in sorted((ROOT / "service" / "store").glob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
            for fn in cls.body:
                if isinstance(fn, ast.FunctionDef) and not fn.name.startswith("_") and fn.returns:
                    out.append((path.name, f"{cls.name}.{fn.name}", ast.unparse(fn.returns)))
    return out


def _is_raw(annotation: str) -> bool:
    """Whether a return annotation lets a stored document (or a cursor over them) out."""
    parts = annotation.replace("[", " ").replace("]", " ").replace(",", " ").replace("|", " ")
    return "dict[str, Any]" in annotation or "Any" in parts.split() or "Cursor" in annotation


def test_no_repository_returns_a_raw_document():
    found = _repository_returns()
    assert ("segments.py", "SegmentRepository.get", "SegmentDoc | None") in found  # read
    raw = [f"{f}: {m} -> {r}" for f, m, r in found if _is_raw(r)]
    assert not raw, "\n".join(raw)


def test_a_raw_return_is_caught():
    assert _is_raw("dict[str, Any] | None") and _is_raw("list[dict[str, Any]]")
    assert _is_raw("Any") and _is_raw("dict[str, dict[str, Any]]") and _is_raw("Iterator[Any]")
    assert not _is_raw("dict[str, int]") and not _is_raw("list[SegmentDoc]")


def test_only_the_storage_layer_holds_pymongo_collections():
    wrong = []
    for package in ("models", "service", "api", "worker", "sim", "cli", "bench", "migrations"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel.startswith(STORAGE):
                continue
            for node in ast.walk(ast.parse(path.read_text(), rel)):
                names = []
                if isinstance(node, ast.ImportFrom) and node.module:
                    names = [f"{node.module}.{a.name}" for a in node.names]
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                held = [n for n in names if n.startswith(HANDLES)]
                wrong += [f"{rel} imports {n}" for n in held]
    assert not wrong, "\n".join(wrong)
