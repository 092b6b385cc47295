"""Fault injection: real read-only and full file systems, signals mid-run, two runs at once.

The file-system cases mount a tiny tmpfs (a read-only one, and one of 64 KiB that fills
up); where the platform does not allow mounting they are skipped with the reason. The
signal and concurrency cases run ``visnav`` as a child process on a tiny notebook or a
tiny experiment function, so each takes seconds.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from visnav import cli

from conftest import write_notebook as _notebook

VISNAV = [sys.executable, "-m", "visnav.cli"]


def _mount_tmpfs(where: Path, options: str) -> None:
    where.mkdir(parents=True, exist_ok=True)
    try:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'mount failed'}); "
                    "mounting needs root or CAP_SYS_ADMIN")


@pytest.fixture
def tiny_fs(tmp_path):
    """A mounted tmpfs of 64 KiB: (mount point, remount read-only callable)."""
    where = tmp_path / "mnt"
    _mount_tmpfs(where, "size=64k,mode=0777")

    def read_only():
        subprocess.run(["mount", "-o", "remount,ro", str(where)], check=True, timeout=30)

    try:
        yield where, read_only
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


def _image(path: Path, seed: int = 0, size=(120, 160)) -> Path:
    rng = np.random.default_rng(seed)
    cv2.imwrite(str(path), rng.integers(0, 256, (*size, 3), dtype=np.uint8))
    return path


def _visnav(*argv, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*VISNAV, *map(str, argv)], capture_output=True, text=True, timeout=300, **kw)


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


# ------------------------------------------------------------------------ file systems


def test_read_only_folder_is_one_line_and_leaves_nothing(tiny_fs, tmp_path):
    where, read_only = tiny_fs
    (where / "out").mkdir()
    read_only()
    a = _image(tmp_path / "a.png")
    proc = _visnav("detect", a, "--out", where / "out")
    assert proc.returncode == cli.EXIT_SYSTEM
    assert "read-only file system" in _one_line(proc.stderr) and str(where / "out") in proc.stderr
    proc = _visnav("synth", "--out", where / "seq", "--frames", "1")
    assert proc.returncode == cli.EXIT_SYSTEM and "read-only" in _one_line(proc.stderr)
    assert list((where / "out").iterdir()) == []


def test_permission_denied_is_one_line(tmp_path):
    import shutil

    out = tmp_path / "locked"
    out.mkdir()
    a = _image(tmp_path / "a.png")
    prefix: list[str] = []
    if os.geteuid() == 0:
        # root passes permission bits by its capabilities: run the command without them.
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root and setpriv (util-linux) is not installed to drop "
                        "CAP_DAC_OVERRIDE, so a permission bit cannot deny a write")
        caps = "-dac_override,-dac_read_search"
        prefix = [setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}", "--"]
    out.chmod(0o555)
    try:
        proc = subprocess.run([*prefix, *VISNAV, "detect", str(a), "--out", str(out)],
                              capture_output=True, text=True, timeout=300)
    finally:
        out.chmod(0o755)
    if prefix and "setpriv:" in proc.stderr:
        pytest.skip(f"cannot drop capabilities here: {proc.stderr.strip()}")
    assert proc.returncode == cli.EXIT_SYSTEM, proc.stderr
    assert "permission denied" in _one_line(proc.stderr) and str(out) in proc.stderr
    assert list(out.iterdir()) == []


def test_full_disk_is_one_line_and_leaves_no_partial_file(tiny_fs, tmp_path):
    where, _ = tiny_fs
    filler = where / "filler"  # fill the file system to the last byte
    with open(filler, "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(b"\0" * 4096)
        except OSError:
            pass
    images = [_image(tmp_path / f"{k}.png", seed=k, size=(240, 320)) for k in range(3)]
    proc = _visnav("detect", *images, "--out", where / "out", "--cost")
    assert proc.returncode == cli.EXIT_SYSTEM
    # A frame's detector warnings may come before the error line.
    lines = [ln for ln in proc.stderr.splitlines() if ": warning: " not in ln]
    assert "Traceback" not in proc.stderr and "no space left on device" in lines[0]
    assert lines[-1].startswith("visnav detect: ") and "input(s) failed" in lines[-1]
    leftovers = [p.name for p in (where / "out").iterdir()] if (where / "out").exists() else []
    assert not [n for n in leftovers if n.startswith(".")]  # no temporary file
    for name in leftovers:  # whatever was written is complete
        assert cv2.imread(str(where / "out" / name)) is not None
    bench = _visnav("bench", "color", "--quick", "--repeats", "1", "--json", where / "b" / "bench.json")
    assert bench.returncode in (0, cli.EXIT_SYSTEM)
    if bench.returncode:
        assert "no space left on device" in bench.stderr.splitlines()[-1]


# ------------------------------------------------------------------------ signals


_FIGURES = ("from visnav.experiments import figure, write_figures\n"
            "write_figures('{name}', {{}}, {{'n': figure(1)}}, figures_path or None)\n")


@pytest.fixture
def notebooks(tmp_path, monkeypatch):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _notebook(nbs / "a_quick.ipynb", _FIGURES.format(name="a_quick"))
    _notebook(nbs / "b_sleep.ipynb", "import time\ntime.sleep(120)")
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    return nbs


def _wait_for(condition, what: str, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _finish(proc: subprocess.Popen) -> None:
    """Kill a child if it still runs and close its pipes."""
    if proc.poll() is None:
        proc.kill()
    proc.communicate(timeout=60)


def _start(*argv, env=None) -> subprocess.Popen:
    """``visnav ARGV`` as a child in its own process group, as a shell job would be."""
    return subprocess.Popen([*VISNAV, *map(str, argv)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


def _send(proc: subprocess.Popen, sig: int) -> None:
    """SIGTERM to the command, as ``kill`` does; SIGINT to its whole group, as Ctrl-C does."""
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


@pytest.mark.parametrize("sig, status, word", [(signal.SIGTERM, 143, "terminated"),
                                               (signal.SIGINT, 130, "interrupted")])
def test_signal_mid_reproduce_ends_tidily(sig, status, word, notebooks, tmp_path):
    out = tmp_path / "reports"
    proc = _start("reproduce", "--out", out)
    try:
        # The first notebook is published (its record, the manifest, then the index) and the
        # second has started: a signal between the record and the index would leave no index.
        _wait_for(lambda: (out / "index.html").exists() and "a_quick" in (out / "index.html").read_text()
                  and list(out.glob(".staging-*/b_sleep.ipynb")),
                  "the second notebook to start")
        _send(proc, sig)
        _, err = proc.communicate(timeout=120)
    finally:
        _finish(proc)
    assert proc.returncode == status
    lines = [ln for ln in err.replace("\r", "\n").splitlines()  # less the progress lines
             if ln.strip() and not ("notebook/s" in ln or "s/notebook" in ln)
             and not re.match(r"running \d+ notebook|\[\d+/\d+\] ", ln)]
    assert lines == [f"visnav reproduce: {word}"], err
    assert not list(out.glob(".staging-*"))
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert [r["name"] for r in runs] == ["a_quick"]  # the finished notebook stays indexed
    assert "a_quick" in (out / "index.html").read_text()


def test_staging_left_by_a_killed_run_is_removed_by_the_next(notebooks, tmp_path):
    out = tmp_path / "reports"
    proc = _start("reproduce", "b_sleep", "--out", out)
    try:
        _wait_for(lambda: list(out.glob(".staging-*/b_sleep.ipynb")), "the notebook to start")
        proc.send_signal(signal.SIGKILL)  # no chance to clean up
        proc.wait(timeout=60)
    finally:
        _finish(proc)
    assert list(out.glob(".staging-*"))
    done = _visnav("reproduce", "a_quick", "--out", out)
    assert done.returncode == 0, done.stderr
    assert not list(out.glob(".staging-*"))


@pytest.mark.parametrize("sig, status, word", [(signal.SIGTERM, 143, "terminated"),
                                               (signal.SIGINT, 130, "interrupted")])
def test_signal_mid_sweep_writes_the_table(sig, status, word, tmp_path):
    pytest.importorskip("distributed")
    grid = tmp_path / "grid.yaml"
    grid.write_text("parameters:\n  seconds: [0.0, 120.0]\n")
    out = tmp_path / "sweep"
    # A point function that sleeps, importable by the workers.
    mod = tmp_path / "slowpoint.py"
    mod.write_text("import time\n\ndef nap(seconds: float = 0.0):\n    time.sleep(seconds)\n"
                   "    return {'slept': seconds}\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = _start("sweep", "slowpoint:nap", grid, "--out", out, "--workers", "2", "--no-progress", env=env)
    try:
        def started():
            st = [json.loads(p.read_text()) for p in out.glob("points/*/status.json")]
            return any(s["status"] == "ok" for s in st) and any(s["status"] == "running" for s in st)
        _wait_for(started, "one point done and one running")
        _send(proc, sig)
        _, err = proc.communicate(timeout=120)
    finally:
        _finish(proc)
    assert proc.returncode == status
    assert _one_line(err) == f"visnav sweep: {word}"  # no worker tracebacks, no dask logs
    table = (out / "sweep.csv").read_text()
    assert ",ok," in table and ",interrupted," in table
    assert table.startswith("id,parameter_seconds,status,")  # a parameter named like a column
    assert (out / "sweep.html").exists()


# ------------------------------------------------------------------------ two runs at once


def test_second_reproduce_into_the_same_folder_refuses(notebooks, tmp_path):
    out = tmp_path / "reports"
    first = _start("reproduce", "b_sleep", "--out", out, "--timeout", "3")
    try:
        _wait_for(lambda: list(out.glob(".staging-*/b_sleep.ipynb")), "the first run to start")
        second = _visnav("reproduce", "a_quick", "--out", out)
        assert second.returncode == cli.EXIT_LOCKED
        line = _one_line(second.stderr)
        assert str(out) in line and "visnav reproduce" in line and f"pid {first.pid}" in line
        first.communicate(timeout=120)
    finally:
        _finish(first)
    assert first.returncode == 1  # its notebook timed out, as asked
    again = _visnav("reproduce", "a_quick", "--out", out)  # the lock went with the first run
    assert again.returncode == 0, again.stderr
    names = {r["name"] for r in json.loads((out / "runs.json").read_text())["runs"]}
    assert names == {"a_quick", "b_sleep"}  # neither run's notebook vanished from the index


def test_second_sweep_into_the_same_folder_refuses(tmp_path):
    pytest.importorskip("distributed")
    from visnav._io import folder_lock
    from visnav import sweep

    grid = {"parameters": {"x": [1.0]}}
    out = tmp_path / "sweep"
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time\nfrom visnav._io import folder_lock\n"
                               f"with folder_lock({str(out)!r}, 'visnav sweep demo'):\n"
                               "    print('held', flush=True)\n    time.sleep(60)\n"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(Exception, match="in use by visnav sweep demo"):
            sweep.run_sweep("visnav.sweep:demo_point", grid, out, progress=False)
        assert not (out / "points").exists()  # nothing ran
    finally:
        _finish(holder)
    with folder_lock(out, "check"):
        pass  # free again once the holder is gone


def test_a_point_that_kills_its_worker_is_one_row_and_no_log_lines(tmp_path):
    pytest.importorskip("distributed")
    (tmp_path / "crashpoint.py").write_text(
        "import os\n\ndef crash(x: float = 0.0):\n    if x > 0:\n        os._exit(3)\n    return {'x': x}\n")
    grid = tmp_path / "grid.yaml"
    grid.write_text("parameters:\n  x: [0.0, 1.0]\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}  # give up at the first crash
    proc = subprocess.run([*VISNAV, "sweep", "crashpoint:crash", str(grid), "--out", str(tmp_path / "s"),
                           "--workers", "1", "--no-progress"], capture_output=True, text=True,
                          timeout=300, env=env)
    assert proc.returncode == 1
    assert "ERROR" not in proc.stderr and "Traceback" not in proc.stderr
    assert _one_line(proc.stderr) == "visnav sweep: 1 of 2 point(s) did not finish"
    assert "worker that ran this point died" in proc.stdout
