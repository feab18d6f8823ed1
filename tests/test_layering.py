"""Every import points down (DESIGN.md, "Dependency direction"): ``models`` <- ``migrations``
<- ``service`` <- (``api``, ``worker``) <- (``cli``, ``bench``); ``sim`` drives the service
over HTTP only (``api.client``) and may use ``models`` and the perception code. Read from
the import graph of the source files: module-level imports and those inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "migrations", "service", "api", "worker", "sim", "bench", "cli")

#: what each package may import of the others
ALLOWED: dict[str, set[str]] = {
    "models": set(),
    "migrations": {"models"},
    "service": {"models", "migrations"},
    "api": {"models", "migrations", "service"},
    "worker": {"models", "service"},
    "sim": {"models", "api.client", "worker"},
    "bench": {"models", "migrations", "service", "api", "worker", "sim"},
    "cli": set(PACKAGES) - {"cli"},
}
#: worker modules that are the worker's process and job bodies (they use the queue and the
#: repositories); every other worker module is perception code: numpy in, numpy out
WORKER_PROCESS = ("worker/jobs/", "worker/main.py")


def imports(path: Path) -> list[str]:
    """The absolute module names ``path`` imports, wherever in the file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append(node.module)
    return found


def edges() -> list[tuple[str, str, str]]:
    """(file, its package, an internal module it imports), for every package file."""
    out = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for module in imports(path):
                if module.split(".")[0] in PACKAGES:
                    out.append((rel, package, module))
    return out


def allowed(package: str, module: str, rel: str) -> bool:
    top = module.split(".")[0]
    if top == package:
        return True
    if package == "worker" and top == "service":
        return rel.startswith(WORKER_PROCESS)
    rules = ALLOWED[package]
    return top in rules or any(module == r or module.startswith(r + ".") for r in rules)


def test_the_graph_is_read():
    found = edges()
    assert ("cli/main.py", "cli", "api.main") in found  # imports inside functions count
    assert any(package == "worker" and m.startswith("service.") for _, package, m in found)


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_points_up(package: str):
    wrong = [f"{rel} imports {m}" for rel, p, m in edges()
             if p == package and not allowed(p, m, rel)]  # fmt: skip
    assert not wrong, "\n".join(wrong)


def test_a_wrong_arrow_is_caught():
    assert not allowed("service", "api.main", "service/x.py")
    assert not allowed("sim", "service.store", "sim/x.py")
    assert not allowed("worker", "service.store", "worker/planes.py")
    assert allowed("worker", "service.store", "worker/jobs/associate.py")
    assert allowed("sim", "api.client", "sim/robot.py") and not allowed("sim", "api.main", "s.py")
