"""The release a user installs: the wheel holds every module, kernel and data file of
the source tree, and the package under test is the installed one.

The wheel is the one ``VSQP_WHEEL`` names (``.ci/run`` sets it to the wheel it built
from the sdist); without it, this test builds one from the tree.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import vsqp_link

SOURCE = Path(__file__).resolve().parents[1] / "src" / "vsqp_link"

pytestmark = [
    pytest.mark.packaging,
    pytest.mark.skipif(not SOURCE.is_dir(), reason="the project's source tree is not here"),
]


def _expected(tree: Path) -> tuple[set[str], set[str]]:
    """What a wheel of ``tree`` must hold, from a walk of the tree alone: each Python
    file and data file at its path, and each Cython source as its compiled module
    (``plant/_kernel.pyx`` as ``plant/_kernel``, whatever the platform's suffix)."""
    files, extensions = set(), set()
    for path in tree.rglob("*"):
        if "__pycache__" in path.parts or not path.is_file():
            continue
        rel = path.relative_to(tree.parent).as_posix()
        if path.suffix in (".py", ".toml", ".typed", ".pyi"):
            files.add(rel)
        elif path.suffix == ".pyx":
            extensions.add(rel.removesuffix(".pyx"))
    return files, extensions


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    named = os.environ.get("VSQP_WHEEL")
    if named:
        return Path(named)
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "-q",
            "-w",
            str(out),
            str(SOURCE.parents[1]),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    (built,) = out.glob("vsqp_link-*.whl")
    return built


def test_the_wheel_holds_every_module_kernel_and_data_file_of_the_tree(wheel):
    files, extensions = _expected(SOURCE)
    assert "vsqp_link/cli/__init__.py" in files and "vsqp_link/plant/_kernel" in extensions
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(files - names)
    assert not missing, f"{wheel.name} lacks {missing}"
    compiled = {n.split(".")[0] for n in names if n.endswith((".so", ".pyd"))}
    assert compiled == extensions, f"{wheel.name}: kernels {sorted(compiled)}"
    # every folder of modules is a package the wheel carries (one without an
    # __init__.py would be left out by the package finder)
    folders = {Path(f).parent.as_posix() for f in files if f.endswith(".py")}
    assert {f"{d}/__init__.py" for d in folders} <= names
    # and nothing of the tree's development files (the tests, the C that Cython writes)
    assert not [n for n in names if n.startswith("tests/") or n.endswith((".c", ".pyx"))]


@pytest.mark.skipif(
    os.environ.get("VSQP_TEST_INSTALLED") != "1", reason="VSQP_TEST_INSTALLED=1 is not set"
)
def test_the_package_under_test_is_the_installed_one_not_the_tree():
    # (.ci/run sets it: the suite runs against the wheel in a fresh environment)
    here = Path(vsqp_link.__file__).resolve()
    assert SOURCE not in here.parents and "site-packages" in here.parts, here


@pytest.mark.skipif(
    importlib.util.find_spec("cibuildwheel") is None, reason="cibuildwheel is not installed"
)
def test_cibuildwheel_builds_cpython_3_11_to_3_13_on_every_platform_and_architecture():
    # what [tool.cibuildwheel] selects, as cibuildwheel itself reads it (no build)
    pythons = ("cp311", "cp312", "cp313")
    platforms = {
        "linux": ("manylinux_x86_64", "manylinux_aarch64"),
        "macos": ("macosx_x86_64", "macosx_arm64"),
        "windows": ("win_amd64",),
    }
    for platform, tags in platforms.items():
        done = subprocess.run(
            [sys.executable, "-m", "cibuildwheel", "--print-build-identifiers"]
            + ["--platform", platform, str(SOURCE.parents[1])],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, done.stderr
        assert set(done.stdout.split()) == {f"{p}-{t}" for p in pythons for t in tags}
