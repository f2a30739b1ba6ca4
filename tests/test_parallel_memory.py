"""Workers give freed heap pages back after each job (nyud.parallel.release_free_memory)."""

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")

# In a fresh interpreter (mallopt is process-wide): with tune_malloc's thresholds, 48 freed 4 MiB
# arrays stay on the heap below a live one (RSS stays up); release_free_memory must return them.
SCRIPT = textwrap.dedent("""
    import os
    import numpy as np
    from nyud.parallel import release_free_memory, tune_malloc

    def rss_mib():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    tune_malloc()
    base = rss_mib()
    blocks = [np.ones(2**19) for _ in range(48)]  # 48 x 4 MiB on the heap
    keep = np.ones(2**19)  # above them: the heap top stays in use
    del blocks
    held = rss_mib() - base
    released = release_free_memory()
    after = rss_mib() - base
    print(held, after, released, keep.size)
""")


def test_freed_heap_pages_are_returned_after_a_job():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    held, after, released, _ = out.stdout.split()
    assert float(held) > 150, "the freed arrays should still be resident before the trim"
    assert released == "True"
    assert float(after) < float(held) - 150


def _count_and_maybe_die(marker_dir: str, name: str, die_once: bool) -> str:
    import os
    from pathlib import Path

    runs = Path(marker_dir) / f"{name}.runs"
    with open(runs, "a") as handle:
        handle.write("x")
    if die_once and runs.stat().st_size == 1:
        import time

        time.sleep(3)  # after the client has gathered the first job's result
        os._exit(1)  # the worker process dies mid-job, as under the OOM killer
    return name


def test_a_finished_job_is_not_run_again_when_its_worker_dies_later(tmp_path):
    from nyud.parallel import run_jobs

    jobs = [(str(tmp_path), "first", False), (str(tmp_path), "second", True)]
    assert run_jobs(_count_and_maybe_die, jobs, workers=1) == ["first", "second"]
    assert (tmp_path / "first.runs").read_text() == "x"  # gathered before the worker died: kept
    assert (tmp_path / "second.runs").read_text() == "xx"  # retried on the restarted worker
