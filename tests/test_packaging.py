"""The wheel installs one namespace: nyud, nyud.metrics, nyud.baselines, nyud.leaderboard.

Builds the wheel, installs it (without dependencies) into a fresh virtual environment that sees
this environment's third-party packages through a .pth file (so nothing is downloaded and the
editable install of the checkout is *not* visible), and imports all four from outside the
checkout. No top-level ``metrics``/``baselines``/``leaderboard`` may be installed.
"""

from __future__ import annotations

import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_installs_single_namespace(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(dist), str(REPO)], check=True, capture_output=True)
    (wheel,) = dist.glob("nyud-*.whl")
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert "nyud" in tops
    assert not tops & {"metrics", "baselines", "leaderboard", "tests", "bench"}

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    target_site = Path(subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True).stdout.strip())
    # third-party packages of this environment, but not its .pth-based editable nyud
    (target_site / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(target_site), str(wheel)], check=True, capture_output=True)
    code = ("import nyud, nyud.metrics, nyud.baselines, nyud.leaderboard, nyud.store, nyud.cli;"
            "import importlib.util as u;"
            "assert all(u.find_spec(m) is None for m in ('metrics','baselines','leaderboard'));"
            "print(nyud.__file__, nyud.metrics.__file__)")
    result = subprocess.run([str(python), "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert str(target_site) in result.stdout and str(REPO) not in result.stdout
