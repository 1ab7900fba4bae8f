"""experiments/gpu/slim_wheel.py: a wheel rewritten without a folder still installs with pip (the
independent check), without that folder and with everything else; bad input fails in one line and
leaves the wheel as it was."""

from __future__ import annotations

import base64
import hashlib
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "gpu"))

import slim_wheel  # noqa: E402

FILES = {
    "toy/__init__.py": b"VALUE = 3\n",
    "toy/_src/core.py": b"def f():\n    return 1\n",
    "toy/test_data/model.xml": b"<mujoco/>" * 1000,
    "toy/test_data/nested/mesh.stl": b"\0" * 5000,
    "toy-1.0.dist-info/METADATA": b"Metadata-Version: 2.1\nName: toy\nVersion: 1.0\n",
    "toy-1.0.dist-info/WHEEL": b"Wheel-Version: 1.0\nGenerator: hand\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    "toy-1.0.dist-info/top_level.txt": b"toy\n",
}


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


@pytest.fixture
def wheel(tmp_path) -> Path:
    path = tmp_path / "toy-1.0-py3-none-any.whl"
    record = "\n".join([*(_record_line(n, d) for n, d in FILES.items()), "toy-1.0.dist-info/RECORD,,"]) + "\n"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in FILES.items():
            z.writestr(name, data)
        z.writestr("toy-1.0.dist-info/RECORD", record)
    return path


def test_the_slimmed_wheel_installs_without_the_folder(wheel, tmp_path):
    before, after = slim_wheel.slim(wheel, ["toy/test_data/"])
    assert after < before
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        record = z.read("toy-1.0.dist-info/RECORD").decode()
    assert not any(n.startswith("toy/test_data/") for n in names)
    assert {"toy/__init__.py", "toy/_src/core.py", "toy-1.0.dist-info/RECORD"} <= names
    assert "test_data" not in record and _record_line("toy/_src/core.py", FILES["toy/_src/core.py"]) in record
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile",
                    "--target", str(target), str(wheel)], check=True)  # fmt: skip
    assert (target / "toy" / "_src" / "core.py").read_bytes() == FILES["toy/_src/core.py"]
    assert not (target / "toy" / "test_data").exists()
    out = subprocess.run([sys.executable, "-c", "import toy; print(toy.VALUE)"], cwd=target, capture_output=True, text=True)
    assert out.stdout.strip() == "3"


def test_bad_input_fails_in_one_line_and_leaves_the_wheel(wheel, tmp_path, capsys):
    original = wheel.read_bytes()
    assert slim_wheel.main([str(wheel), "toy/nothing_here/"]) == 2
    assert slim_wheel.main([str(wheel), "toy/test_data"]) == 2  # a prefix that is not a folder
    assert slim_wheel.main([str(tmp_path / "missing.whl"), "toy/test_data/"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("error: ") for line in lines)
    assert "toy/nothing_here/" in lines[0] and "'/'" in lines[1] and "missing.whl" in lines[2]
    assert wheel.read_bytes() == original
    assert [p.name for p in tmp_path.iterdir()] == [wheel.name]  # no temporary file left beside it
