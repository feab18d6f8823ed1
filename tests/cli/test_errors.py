"""The CLI fails in one clear line with a non-zero exit, never a traceback (issue 22)."""

from __future__ import annotations

import socket
import subprocess
import sys

from cli.main import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_no_service_at_the_url_is_one_line(capsys):
    url = f"http://127.0.0.1:{_free_port()}"
    assert main(["query", "classes", "--url", url, "--api-key", "k" * 20]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"objectworld query: cannot reach {url}")


def test_an_unknown_world_is_one_line(capsys, tmp_path):
    assert main(["sim", "render", "nosuchworld", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nosuchworld" in err[0] and "office" in err[0]


def test_a_closed_pipe_is_not_a_traceback():
    # `objectworld ... | head -1`: the reader stops early; 20 worlds (400 KB) overflow the
    # pipe's buffer, so the writer does meet the closed pipe
    code = ("import sys; from cli.main import main; "
            "rc = [main(['sim', 'generate', '--seed', '1', '--classes', '100', "
            "'--objects', '600']) for _ in range(20)]; sys.exit(max(rc))")  # fmt: skip
    proc = subprocess.run(f"{sys.executable} -c \"{code}\" | head -1", shell=True,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.stdout.startswith("#") and "Traceback" not in proc.stderr, proc.stderr


def test_keys_refuse_to_create_a_database_unless_asked(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("OBJECTWORLD_MONGODB_URI", raising=False)
    data = tmp_path / "nowhere"
    assert main(["--data-dir", str(data), "keys", "create", "--role", "robot"]) == 1
    assert "no database in" in capsys.readouterr().err and not data.exists()
    assert main(["--data-dir", str(data), "keys", "create", "--role", "robot", "--init"]) == 0
    out = capsys.readouterr()
    assert out.out.startswith("ow_") and f"embedded database in {data.resolve()}" in out.err


def test_query_map_filters_or_fails_and_json_prints_the_api_objects(api, capsys):
    import json

    from tests.helpers.app import process_all
    from tests.helpers.live import serve
    from tests.helpers.scenes import BOX, frame_parts, render, table_world

    shot = render(table_world({"box": BOX}), {1: (0, 2.4, 2.0, 0.0)}, eye=(3.4, 2.8, 1.45))
    api.http.post("/v1/frames", headers=api.headers("robot"),
                  **frame_parts(shot, "b0", seconds=0, map_id="lab"))  # fmt: skip
    assert process_all(api) == 1
    key = api.keys["operator"]
    with serve(api.http.app) as url:
        common = ["--url", url, "--api-key", key]
        assert main(["query", "instances", "--map", "nosuch", *common]) == 1
        assert "nosuch" in capsys.readouterr().err
        assert main(["query", "classes", "--map", "lab", "--json", *common]) == 0
        listed = json.loads(capsys.readouterr().out)
        assert len(listed) == 1 and {"class_id", "instance_ids"} <= set(listed[0])


def test_the_service_url_is_resolved_in_one_place(monkeypatch):
    import argparse

    from cli.tools import service_url
    from service.settings import Settings

    none = argparse.Namespace(url=None)
    monkeypatch.delenv("OBJECTWORLD_URL", raising=False)
    monkeypatch.setenv("OBJECTWORLD_PORT", "9123")
    assert service_url(none, Settings()) == "http://127.0.0.1:9123"
    monkeypatch.setenv("OBJECTWORLD_HOST", "0.0.0.0")  # up listening everywhere
    assert service_url(none, Settings()) == "http://127.0.0.1:9123"
    monkeypatch.setenv("OBJECTWORLD_URL", "http://robot-server:8000")
    assert service_url(none, Settings()) == "http://robot-server:8000"
    assert service_url(argparse.Namespace(url="http://x:1"), Settings()) == "http://x:1"
