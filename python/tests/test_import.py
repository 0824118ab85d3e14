"""The package refuses to run on another iceoryx2 than the server's, with a
message that says what to install; the three places that name the version agree."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

import pytest

import vibroplant as vp

from conftest import PYTHON_DIR, REPO


def test_installed_iceoryx2_is_the_pinned_one():
    import importlib.metadata

    assert importlib.metadata.version("iceoryx2") == vp.IOX2_VERSION


def test_pin_and_cargo_lock_name_the_same_iceoryx2():
    pyproject = (PYTHON_DIR / "pyproject.toml").read_text()
    pins = re.findall(r'"iceoryx2==([^"]+)"', pyproject)
    assert pins == [vp.IOX2_VERSION]
    lock = (REPO / "Cargo.lock").read_text()
    rust = re.findall(r'name = "iceoryx2"\nversion = "([^"]+)"', lock)
    assert rust == [vp.IOX2_VERSION], f"Cargo.lock has iceoryx2 {rust}, python pins {vp.IOX2_VERSION}"


@pytest.mark.parametrize("found", ["0.9.0", "0.10.1", "1.0.0", None])
def test_other_versions_are_refused_naming_both(found):
    with pytest.raises(vp.Iceoryx2VersionError) as err:
        vp.check_iceoryx2_version(found)
    message = str(err.value)
    assert vp.IOX2_VERSION in message
    assert f"pip install iceoryx2=={vp.IOX2_VERSION}" in message
    assert (found or "is not installed") in message
    assert isinstance(err.value, ImportError)


def test_import_fails_clearly_on_a_mismatch():
    # A fresh interpreter in which iceoryx2 reports another version.
    script = textwrap.dedent(
        """
        import importlib.metadata
        real = importlib.metadata.version
        importlib.metadata.version = lambda name: "0.9.0" if name == "iceoryx2" else real(name)
        try:
            import vibroplant
        except ImportError as e:
            print(type(e).__name__, e)
        else:
            print("imported")
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("Iceoryx2VersionError"), out.stdout + out.stderr
    assert "needs the iceoryx2 Python package 0.10.0" in out.stdout
    assert "0.9.0 is installed" in out.stdout
