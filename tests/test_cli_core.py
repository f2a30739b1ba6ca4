"""The nyud command line through a subprocess: help, exit codes, one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from nyud.store import DatasetStore
from tests.store_fixtures import NAMES, fill_version


def nyud(*args, env_home=None):
    env = None
    if env_home is not None:
        import os

        env = {**os.environ, "NYUD_HOME": str(env_home)}
    return subprocess.run([sys.executable, "-m", "nyud", *args], capture_output=True, text=True, env=env)


@pytest.fixture
def home(tmp_path):
    store = DatasetStore(tmp_path)
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    return tmp_path


def test_help_lists_every_command_and_each_has_help():
    from nyud.cli import build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    assert {"versions", "verify", "diff"} <= set(commands)
    top = nyud("--help")
    assert top.returncode == 0 and "versions" in top.stdout
    for name in commands:
        result = nyud(name, "--help")
        assert result.returncode == 0, (name, result.stderr)
        assert "usage: nyud" in result.stdout


def test_versions_and_verify_ok(home):
    result = nyud("versions", "syn", env_home=home)
    assert result.returncode == 0 and "syn@1.0.0" in result.stdout and "frames=4" in result.stdout
    result = nyud("verify", "syn@1.0.0", env_home=home)
    assert result.returncode == 0 and "OK" in result.stdout


def test_user_errors_are_one_line_exit_2(home):
    for args, needle in [
        (("verify", "nope@1.0.0"), "no such dataset"),
        (("verify", "syn@9.9.9"), "no such version"),
        (("verify", "syn@"), "NAME@VERSION"),
        (("diff", "syn@1.0.0", "syn@x.y"), "semantic version"),
    ]:
        result = nyud(*args, env_home=home)
        assert result.returncode == 2, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("nyud: ") and needle in lines[0], lines
        assert "Traceback" not in result.stderr


def test_debug_shows_traceback(home):
    result = nyud("--debug", "verify", "nope@1.0.0", env_home=home)
    assert result.returncode != 0 and "Traceback" in result.stderr


def test_bad_option_exits_2():
    result = nyud("versions", "--no-such-option")
    assert result.returncode == 2 and "unrecognized arguments" in result.stderr


def test_verify_reports_tampering_exit_1(home):
    import os

    data = home / "syn" / "1.0.0" / "CHANGELOG.md"
    os.chmod(data, 0o644)
    data.write_text(data.read_text().replace("First", "Last"))
    result = nyud("verify", "syn@1.0.0", env_home=home)
    assert result.returncode == 1 and "CHANGELOG.md" in result.stderr and "FAILED" in result.stdout


def test_diff_cli(home):
    store = DatasetStore(home)
    with store.create("syn", "1.1.0", names=NAMES, parent="1.0.0") as writer:
        fill_version(writer, n=6)
    result = nyud("diff", "syn@1.0.0", "1.1.0", env_home=home)
    assert result.returncode == 0 and "minor change" in result.stdout and "added frames (2)" in result.stdout
