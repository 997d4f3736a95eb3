"""The type stubs (posefm/_posefm.pyi) say what the extension really has: mypy's stubtest."""

import subprocess
import sys


def test_stubs_match_the_extension():
    # pyo3 classes are disjoint bases (PEP 800); the stubs mark them @final, which says more.
    p = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "posefm._posefm", "--ignore-disjoint-bases"],
        capture_output=True, text=True,
    )
    assert p.returncode == 0, p.stdout + p.stderr
