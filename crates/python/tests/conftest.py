"""Shared helpers of the ibuvs tests: the repository root and the testbed CLI."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ibuvs

ROOT = Path(ibuvs.repo_root()).resolve()
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


def testbed_cli() -> list[str]:
    """The testbed binary: $IBUVS_TESTBED, else target/debug/testbed (built by cargo test), else
    `cargo run --bin testbed`."""
    if os.environ.get("IBUVS_TESTBED"):
        return [os.environ["IBUVS_TESTBED"]]
    built = ROOT / "target" / "debug" / "testbed"
    if built.exists():
        return [str(built)]
    cargo = shutil.which("cargo") or "cargo"
    return [cargo, "run", "--quiet", "--bin", "testbed", "--"]


def run_cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(testbed_cli() + list(args), cwd=ROOT, capture_output=True, text=True, check=check)


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT
