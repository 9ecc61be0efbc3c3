"""The oracles are only independent if they are the versions pinned in
scripts/oracles.txt: a stale .venv or TONUS_PYTHON=python3 would otherwise
run whatever is installed. Every oracle script calls require() first."""

import os
import sys
from importlib import metadata
from pathlib import Path

# TONUS_ORACLE_PINS: another pins file (the test of this check uses one).
PINS = Path(os.environ.get("TONUS_ORACLE_PINS") or Path(__file__).resolve().parent.parent / "oracles.txt")


def pinned():
    out = {}
    for line in PINS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            out[name.strip().lower()] = version.strip()
    return out


def require(*names):
    """Exits with a message unless each distribution is installed at its pin."""
    pins = pinned()
    wrong = []
    for name in names:
        want = pins.get(name.lower())
        if want is None:
            wrong.append(f"{name} is not pinned in {PINS}")
            continue
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = None
        if have != want:
            wrong.append(f"{name} {have or 'missing'} (pinned {want})")
    if wrong:
        sys.exit(
            "oracle versions differ from scripts/oracles.txt: "
            + "; ".join(wrong)
            + f" (python {sys.executable}); run scripts/setup-oracles"
        )
