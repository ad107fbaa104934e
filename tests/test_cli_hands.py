from __future__ import annotations

import subprocess
import sys

from PIL import Image


def run(*args):
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", *args], capture_output=True, text=True)


def test_hands_list_and_show(tmp_path):
    assert "dlr_hit2" in run("hands", "list").stdout.split()
    png = tmp_path / "hand.png"
    shown = run("hands", "show", "dlr_hit2", "--render", str(png))
    assert shown.returncode == 0, shown.stderr
    assert "hand dlr_hit2: 20 joints (15 free)" in shown.stdout
    assert "= 1 * middle_j2 + 0" in shown.stdout
    width, height = Image.open(png).size
    assert width > 600 and height > 300
    assert not list(tmp_path.glob(".hand*"))  # no temporary file left behind


def test_hands_show_unknown_name_and_bad_urdf(tmp_path):
    unknown = run("hands", "show", "dlr_hit3")
    assert unknown.returncode == 1 and "did you mean dlr_hit2" in unknown.stderr
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'>")
    broken = run("hands", "show", str(bad))
    assert broken.returncode == 1 and "not valid XML" in broken.stderr
    for result in (unknown, broken):
        assert "Traceback" not in result.stderr
