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


#: ROS 1's Python modules the interop tests use, and Debian's packages of them.
ROS1_NEEDS = ("rosbag", "genpy", "sensor_msgs.msg", "nav_msgs.msg", "geometry_msgs.msg",
              "tf2_msgs.msg", "rosgraph_msgs.msg")
ROS1_INSTALL = "python3-rosbag python3-sensor-msgs python3-nav-msgs python3-tf2-msgs"
#: The script that writes and reads ROS 1 bags with ROS 1's own rosbag.
ROS1_REFERENCE = ROOT / "tests" / "slam" / "ros1_reference.py"


@pytest.fixture(scope="session")
def ros1_python() -> str:
    """A Python that imports ROS 1's rosbag and messages (Debian's, for the system
    Python, not the project's environment): ``JISA_ROS1_PYTHON``, else the system's."""
    candidates = [os.environ.get("JISA_ROS1_PYTHON", ""), "/usr/bin/python3"]
    probe = "import " + ", ".join(ROS1_NEEDS)
    for python in filter(None, candidates):
        if Path(python).exists() and subprocess.run(
                [python, "-c", probe], capture_output=True, timeout=60).returncode == 0:
            return python
    pytest.skip(f"no Python with ROS 1's rosbag (Debian: apt-get install {ROS1_INSTALL}, "
                "or set JISA_ROS1_PYTHON)")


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
