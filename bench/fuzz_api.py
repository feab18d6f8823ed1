"""``make fuzz``: schemathesis against the OpenAPI schema of a running ``objectworld up``.

Runs every operation with generated inputs under an admin key (which may call everything)
and checks that no answer is a 5xx. Prints the schemathesis summary; exits non-zero on a
server error."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bench.runner import running_service


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--max-examples", type=int, default=50)
    args = parser.parse_args()
    with running_service(workers=1) as service:
        cmd = [
            str(Path(sys.executable).with_name("schemathesis")),
            "run",
            f"{service.url}/openapi.json",
            "--header",
            f"X-API-Key: {service.admin_key}",
            "--checks",
            "not_a_server_error",
            "--max-examples",
            str(args.max_examples),
            "--generation-deterministic",
            "--suppress-health-check",
            "all",
        ]
        print(
            "running:", " ".join(c if service.admin_key not in c else "X-API-Key: ***" for c in cmd)
        )
        return subprocess.call(cmd)


if __name__ == "__main__":
    raise SystemExit(main())
