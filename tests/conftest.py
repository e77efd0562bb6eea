"""Fixtures the whole suite shares."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a wheel is built from: the tree, without what is not the product.
_SKIP = shutil.ignore_patterns(".git", ".venv", "build", "dist", "runs", "*.egg-info",
                               "__pycache__", ".*_cache", ".hypothesis", "tests",
                               "benchmarks", "docs")


def _pip(*args: str, timeout_s: float) -> None:
    done = subprocess.run([sys.executable, "-m", "pip", *args, "--no-deps", "--quiet",
                           "--disable-pip-version-check"],
                          capture_output=True, text=True, timeout=timeout_s, check=False)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.fixture(scope="session")
def jisa_wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project's wheel, built once per test run from a copy of the tree (so that the
    build's `build/` and egg-info do not touch the checkout the editable install uses)."""
    where = tmp_path_factory.mktemp("wheel")
    src = where / "src"
    shutil.copytree(ROOT, src, ignore=_SKIP)
    _pip("wheel", str(src), "-w", str(where / "dist"), timeout_s=120)
    wheels = list((where / "dist").glob("jisa-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.fixture(scope="session")
def jisa_site(jisa_wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """That wheel installed into a folder of its own (put it on PYTHONPATH to run it)."""
    site = tmp_path_factory.mktemp("site")
    _pip("install", "--target", str(site), str(jisa_wheel), timeout_s=120)
    return site


@pytest.fixture()
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 400 KiB file system: a load session writes several MB."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mnt)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
