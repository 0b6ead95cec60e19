"""TLS file naming and identities: where a robot's certificates live and whose they are.

A certificate folder holds `ca.pem` and one `<name>.pem`/`<name>.key` pair per identity;
an identity is a process name, `supervisor` (it hosts the router) or `operator` (tools
and people). `placemate certs` writes such a folder; the bus reads it.
"""

from __future__ import annotations

import re
from pathlib import Path

ROUTER_IDENTITY = "supervisor"
OPERATOR_IDENTITY = "operator"
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def ca_path(folder: Path) -> Path:
    return folder / "ca.pem"


def cert_path(folder: Path, name: str) -> Path:
    return folder / f"{name}.pem"


def key_path(folder: Path, name: str) -> Path:
    return folder / f"{name}.key"
