"""``objectworld db usage``: bytes per collection of the service's database."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from migrations.runner import apply_all
from service.store import Store
from service.store.usage import collection_bytes

ROOT = Path(__file__).resolve().parents[2]


def test_db_usage_lists_each_collection_with_its_bytes(wire_uri, wire_db):
    apply_all(wire_db)
    store = Store(wire_db)
    store.blobs.put(b"x" * 100_000, content_type="image/png")
    usage = collection_bytes(wire_db)
    assert usage["blobs"]["documents"] == 1 and usage["blobs"]["bytes"] >= 100_000
    env = dict(os.environ, OBJECTWORLD_MONGODB_URI=wire_uri, OBJECTWORLD_DATABASE=wire_db.name)
    out = subprocess.run(
        [sys.executable, "-m", "cli", "db", "usage"],
        env=env, cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line.split()[1:] for line in out.stdout.splitlines()[1:]}
    assert rows["blobs"][0] == "1" and float(rows["blobs"][1]) >= 0.1  # documents, MB
    assert "frames" in rows and "total" in rows
