"""The Debian packages: tools/build_deb.sh builds them from a clean copy of the tree, checks what each
holds (dpkg-deb) and that their dependencies are installed (apt-get -s), unpacks them into a temporary
root (dpkg --root) and runs from there padpose_selftest, the module, ``padpose estimate`` on a rendered
frame with known truth, and find_package(padpose) and pkg-config consumers. Nothing is installed: the
system's package list is the same before and after.

Runs where it can (dpkg-dev, debhelper, dh-python, fakeroot, python3-numpy and python3-yaml from
requirements/apt-test.txt); skips with the reason elsewhere, and inside a Debian build itself.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("libpadpose0", "libpadpose-dev", "padpose-tools", "python3-padpose")


def _why_not() -> str | None:
    if os.environ.get("PADPOSE_DEB_BUILD"):
        return "running inside a Debian package build (debian/rules sets PADPOSE_DEB_BUILD)"
    missing = [t for t in ("dpkg-buildpackage", "dh", "dh_python3", "git") if shutil.which(t) is None]
    if missing:
        return f"{', '.join(missing)} not found (apt-get install dpkg-dev debhelper dh-python fakeroot)"
    if not (ROOT / ".git").exists():
        return f"{ROOT} is not a git checkout (build_deb.sh copies the files git tracks)"
    return None


def _system_packages() -> str:
    return subprocess.run(["dpkg-query", "-W", "-f=${Package} ${Version} ${Status}\n"],
                          capture_output=True, text=True, check=True).stdout


@pytest.mark.slow
@pytest.mark.skipif(_why_not() is not None, reason=str(_why_not()))
def test_packages_build_and_work_without_installing(tmp_path):
    before = _system_packages()
    proc = subprocess.run([str(ROOT / "tools" / "build_deb.sh"), "--keep", str(tmp_path)],
                          capture_output=True, text=True, timeout=3600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    assert _system_packages() == before  # nothing was installed or removed
    assert "checked in a temporary root; nothing installed" in out
    # dpkg-deb: each package holds its files; apt-get -s: every dependency is already on this machine
    assert len(re.findall(r"the \d+ expected paths are there", out)) == len(PACKAGES), out[-3000:]
    assert "every dependency is installed" in out

    debs = sorted(p.name.split("_")[0] for p in tmp_path.glob("*.deb") if "-dbgsym_" not in p.name)
    assert debs == sorted(PACKAGES), debs

    # The installed C++ test binary ran every test and none failed.
    m = re.search(r"^(\d+) passed, (\d+) failed$", out, re.M)
    assert m, out[-3000:]
    assert int(m.group(1)) > 0 and int(m.group(2)) == 0, m.group(0)

    # The module came from the package (unpacked in the temporary root), and `padpose estimate --bbox`
    # recovered the rendered camera position (4 m above the pad, debian/tests/estimate) within 20 mm.
    assert "from (root)/usr/lib/python3/dist-packages/padpose/" in out, out[-3000:]
    m = re.search(r"error ([0-9.]+) mm, reprojection ([0-9.]+) px", out)
    assert m, out[-3000:]
    assert float(m.group(1)) < 20.0 and float(m.group(2)) < 1.0, m.group(0)

    # find_package(padpose) and pkg-config both built a program that prints the library version.
    assert out.count("padpose 0.") >= 3, out[-3000:]
    assert "build_deb.sh: OK" in out
