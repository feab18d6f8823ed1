"""``make fuzz``: schemathesis against the OpenAPI schema of a running ``objectworld up``.

Runs every operation with generated inputs under an admin key (which may call everything),
valid and invalid ones (``--mode all``), every phase (examples, coverage, fuzzing and the
stateful phase that follows the schema's links) and every check: no 5xx, statuses, headers
and bodies as documented, invalid input refused, valid input accepted, ``Allow`` headers.
Prints the schemathesis summary; exits non-zero on any failure. Arguments after ``--`` go
to ``schemathesis run`` as they are."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bench.runner import running_service

#: per-operation exceptions, each with its reason
CONFIG = Path(__file__).resolve().parents[1] / "schemathesis.toml"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--max-examples", type=int, default=60)
    parser.add_argument("--seed", type=int, default=1, help="schemathesis' random seed")
    parser.add_argument("extra", nargs="*", help="more schemathesis options (after --)")
    args = parser.parse_args()
    with running_service(workers=1) as service:
        cmd = [
            str(Path(sys.executable).with_name("schemathesis")),
            "--config-file",
            str(CONFIG),
            "run",
            f"{service.url}/openapi.json",
            "--header",
            f"X-API-Key: {service.admin_key}",
            "--max-examples",
            str(args.max_examples),
            "--seed",
            str(args.seed),
            "--suppress-health-check",
            "all",
            *args.extra,
        ]
        print(
            "running:", " ".join(c if service.admin_key not in c else "X-API-Key: ***" for c in cmd)
        )
        return subprocess.call(cmd)


if __name__ == "__main__":
    raise SystemExit(main())
