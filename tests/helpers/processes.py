"""The child processes of ``objectworld up`` and their memory, read from /proc."""

from __future__ import annotations

from pathlib import Path


def children_of(pid: int) -> dict[str, int]:
    """{api|worker|scheduler: pid} of ``up``'s child processes, from /proc."""
    found: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == pid and b"cli" in argv:
            for name in ("api", "worker", "scheduler"):
                if name.encode() in argv:
                    found[name] = int(entry.name)
    return found


def rss_bytes(pid: int) -> int:
    """A process's resident set size."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise LookupError(f"no VmRSS for pid {pid}")
