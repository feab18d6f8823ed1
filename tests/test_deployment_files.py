"""docker-compose.yml and the Dockerfile cannot run here (no Docker engine); check what can
be checked: every command is a real CLI command, every variable a real setting."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from cli.main import build_parser
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def test_compose_services_run_real_commands_with_real_settings():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"mongo", "api", "worker", "scheduler"} <= set(services)
    assert services["mongo"]["image"] == "mongo:7"
    assert any(v.endswith(":/data/db") for v in services["mongo"]["volumes"])
    parser = build_parser()
    fields = set(Settings.model_fields)
    for name, service in services.items():
        if name == "mongo":
            continue
        command = service["command"]
        assert command[0] == "objectworld"
        parser.parse_args(command[1:])  # exits (fails the test) on an unknown command/flag
        for var in service["environment"]:
            assert var.startswith("OBJECTWORLD_")
            assert var.removeprefix("OBJECTWORLD_").lower() in fields, var
        assert "mongo:27017" in service["environment"]["OBJECTWORLD_MONGODB_URI"]
    assert "replicas" not in services["worker"].get("deploy", {})  # --scale worker=N works


#: libraries open3d links that python:3.11-slim lacks, and the Debian package of each
SLIM_LACKS = {"libGL.so.1": "libgl1", "libEGL.so.1": "libegl1", "libX11.so.6": "libx11-6",
              "libusb-1.0.so.0": "libusb-1.0-0", "libgomp.so.1": "libgomp1"}  # fmt: skip


def test_dockerfile_copies_every_package_and_leaves_the_test_extras_out():
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in dockerfile
    copied = {line.split()[1] for line in dockerfile.splitlines() if line.startswith("COPY ")}
    packages = {
        p.split(".")[0]
        for p in __import__("tomllib").loads((ROOT / "pyproject.toml").read_text())["tool"][
            "setuptools"
        ]["packages"]
    }
    assert packages <= copied
    assert "pip install" in dockerfile and "[test]" not in dockerfile
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    assert all(compose[s].get("build") == "." for s in ("api", "worker", "scheduler"))


def test_dockerfile_installs_the_libraries_open3d_links():
    """What ``ldd`` says open3d's library needs, of those a slim image lacks, the
    Dockerfile installs (the Makefile installs libusb here, which the image lacks too)."""
    import shutil
    import subprocess

    import open3d

    if shutil.which("ldd") is None:
        pytest.skip("no ldd")
    library = next(Path(open3d.__file__).parent.glob("libOpen3D.so*"))
    linked = subprocess.run(["ldd", str(library)], capture_output=True, text=True).stdout
    needed = {name for name in SLIM_LACKS if name in linked}
    assert {"libGL.so.1", "libEGL.so.1", "libX11.so.6"} <= needed  # why slim images break
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert all(SLIM_LACKS[name] in dockerfile for name in needed), needed
    assert "libusb-1.0-0" in (ROOT / "Makefile").read_text()
