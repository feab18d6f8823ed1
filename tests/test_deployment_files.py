"""docker-compose.yml and the Dockerfile cannot run here (no Docker engine); check what can
be checked: every command is a real CLI command, every variable a real setting."""

from __future__ import annotations

from pathlib import Path

import yaml

from service.cli import build_parser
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


def test_dockerfile_installs_with_the_makefile():
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "make install" in dockerfile and "FROM python:3.11" in dockerfile
    copied = {line.split()[1] for line in dockerfile.splitlines() if line.startswith("COPY ")}
    packages = {
        p.split(".")[0]
        for p in __import__("tomllib").loads((ROOT / "pyproject.toml").read_text())["tool"][
            "setuptools"
        ]["packages"]
    }
    assert packages <= copied
    makefile = (ROOT / "Makefile").read_text()
    assert "libusb-1.0-0" in makefile
