"""Shared fixtures: the repository's model files and the `wdrq` CLI the package is checked against."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
MODEL_FIXTURES = sorted(FIXTURES.glob("*.wdrq"))
AUTHORS_WEIGHTS = Path(os.environ.get("WDRQ_AUTHORS_WEIGHTS", ROOT.parent / "shared" / "authors-weights"))


def _cli() -> Path | None:
    """The `wdrq` binary: $WDRQ_CLI, else target/{release,debug}/wdrq, else on PATH."""
    if "WDRQ_CLI" in os.environ:
        return Path(os.environ["WDRQ_CLI"])
    for profile in ("debug", "release"):
        candidate = ROOT / "target" / profile / "wdrq"
        if candidate.is_file():
            return candidate
    found = shutil.which("wdrq")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def cli():
    """Runs the CLI with arguments and returns its stdout; fails the test if it fails."""
    binary = _cli()
    if binary is None:
        pytest.fail("no wdrq binary: build it (cargo build -p trainer) or set WDRQ_CLI")

    def run(*args: str) -> str:
        done = subprocess.run([str(binary), *args], capture_output=True, text=True)
        assert done.returncode == 0, f"wdrq {' '.join(args)} failed: {done.stderr}"
        return done.stdout

    return run
