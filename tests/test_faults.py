"""Faults, reproduced as they happen: real processes, real signals, a real file size limit.

Each test starts ``python -m lcons run`` in a subprocess on a numpy-backend scenario (no kernel
compilation, so timings are a few seconds at most) and checks what a user sees: the exit code,
exactly one line on stderr and no traceback, and what is left in the output directory.
"""

import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from lcons.scenario.build import load_scenario
from lcons.simulate import simulate
from lcons.trace import read_trace

#: objective I, three rigid bodies, numpy backend: ~0.4 ms per RK4 step here, so t_final = 1000 s
#: runs for minutes (the tests stop it) and the dt below sets the length of the shorter runs
SCENARIO = """\
name: fault
group: SO3
objective: 1
agents:
  inertia: [0.23, 0.28, 0.35]
  initial:
    - {euler_deg: [20, 20, 20]}
    - {euler_deg: [30, 30, 30]}
    - {euler_deg: [50, 50, 50]}
graph: {kind: path}
controller: {Kp: 1.0, KD: 2.0}
integrator: {method: rkmk4, dt: 0.001, t_final: T_FINAL, backend: numpy}
output: {every: 10}
"""
WAIT_S = 60.0


def scenario(tmp_path: Path, t_final: float) -> Path:
    path = tmp_path / f"fault-{t_final:g}.yaml"
    path.write_text(SCENARIO.replace("T_FINAL", repr(float(t_final))))
    return path


def start(cfg: Path, out: Path, *extra: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lcons", "run", str(cfg), "-o", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def partials(out: Path) -> list[Path]:
    return sorted(out.glob(".trace.h5.partial-*")) if out.exists() else []


def wait_for_partial(proc: subprocess.Popen, out: Path) -> Path:
    """The run's partial file, once it exists (the run is then integrating)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        found = partials(out)
        if found:
            return found[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    raise AssertionError("no partial file appeared")


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=WAIT_S)
    return proc.returncode, out, err


def one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


@pytest.fixture
def procs():
    """Processes a test started; killed if the test leaves any running."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.slow
@pytest.mark.subprocess
def test_kill_9_leaves_a_partial_file_that_the_next_run_removes(tmp_path, procs):
    out = tmp_path / "out"
    procs.append(proc := start(scenario(tmp_path, 1000), out))
    partial = wait_for_partial(proc, out)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert partials(out) == [partial]  # nothing can clean up after SIGKILL ...
    code, _, err = finish(start(scenario(tmp_path, 0.05), out))
    assert code == 0, err
    assert partials(out) == []  # ... so the next run into the directory does
    assert sorted(p.name for p in out.iterdir()) == ["trace.h5"]
    assert read_trace(out / "trace.h5").attrs["status"] == "completed"


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_live_run_is_never_touched_and_sigterm_keeps_its_trace(tmp_path, procs):
    out = tmp_path / "out"
    procs.append(first := start(scenario(tmp_path, 1000), out))
    partial = wait_for_partial(first, out)
    code, _, err = finish(start(scenario(tmp_path, 0.05), out))
    assert code == 2
    assert one_line(err) == f"{out / 'trace.h5'}: another run is writing it ({partial}); wait for it, " \
                            "or pass -o DIR (or --overwrite: the last to finish wins)"
    assert partials(out) == [partial] and first.poll() is None
    time.sleep(0.3)  # a few records more
    first.send_signal(signal.SIGTERM)
    code, stdout, err = finish(first)
    assert code == 128 + signal.SIGTERM, err
    assert "interrupted (SIGTERM) after t = " in stdout and err == ""
    trace = read_trace(out / "trace.h5")
    assert trace.attrs["status"] == "interrupted" and trace.attrs["interrupt_signal"] == "SIGTERM"
    assert len(trace["time"]) >= 2 and trace["agents/g"].shape[0] == len(trace["time"])
    assert sorted(p.name for p in out.iterdir()) == ["trace.h5"]


@pytest.mark.slow
@pytest.mark.subprocess
def test_two_runs_into_one_directory_one_wins_the_other_exits_2(tmp_path, procs):
    out = tmp_path / "out"
    cfg = scenario(tmp_path, 1.0)
    procs.extend([start(cfg, out), start(cfg, out)])
    results = [finish(p) for p in procs]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 2], results
    loser = next(err for code, _, err in results if code == 2)
    line = one_line(loser)
    # the loser names the other run's file: its partial file, or the trace if it had finished
    assert line.startswith(f"{out / 'trace.h5'}: ") and \
        ("another run is writing it (" in line or "a trace is already there" in line)
    assert sorted(p.name for p in out.iterdir()) == ["trace.h5"]
    assert read_trace(out / "trace.h5").attrs["status"] == "completed"


@pytest.mark.slow
@pytest.mark.subprocess
def test_concurrent_overwrites_last_wins_and_readers_never_see_a_partial_file(tmp_path, procs):
    out = tmp_path / "out"
    cfg = scenario(tmp_path, 0.3)
    assert finish(start(cfg, out))[0] == 0
    seen, problems, stop = [], [], threading.Event()

    def reader():
        while not stop.is_set():
            try:
                trace = read_trace(out / "trace.h5")
                seen.append(trace.attrs["finished_utc"])
                assert trace.attrs["status"] == "completed" and len(trace["time"]) == 31
            except Exception as exc:  # noqa: BLE001 - every failure is a finding
                problems.append(repr(exc))

    thread = threading.Thread(target=reader)
    thread.start()
    try:
        for _ in range(2):
            batch = [start(cfg, out, "--overwrite") for _ in range(3)]
            procs.extend(batch)
            assert [finish(p)[0] for p in batch] == [0, 0, 0]
    finally:
        stop.set()
        thread.join()
    assert not problems, problems[:3]
    assert len(seen) > 10
    assert sorted(p.name for p in out.iterdir()) == ["trace.h5"]


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG, as on a full disk
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_full_disk_is_one_line_exit_1_and_leaves_nothing(tmp_path, backend):
    out = tmp_path / "out"
    cfg = scenario(tmp_path, 10.0)
    if backend == "compiled":  # the kernels must be in numba's cache already: under the limit it cannot be written
        from lcons.scenario import load_scenario
        from lcons.simulate import simulate

        simulate(load_scenario(cfg, ["integrator.backend=compiled", "integrator.t_final=0.01"]).problem)
    proc = start(cfg, out, "--set", f"integrator.backend={backend}", "--set", "output.every=1", preexec_fn=_limit_file_size)
    code, stdout, err = finish(proc)
    assert code == 1, (code, err[-2000:])
    assert one_line(err) == f"{out / 'trace.h5'}: cannot write the trace: File too large"
    assert stdout == ""
    assert not out.exists()  # the run made the directory, and removed it again


@pytest.mark.slow
@pytest.mark.subprocess
def test_output_directory_removed_mid_run(tmp_path, procs):
    out = tmp_path / "out"
    procs.append(proc := start(scenario(tmp_path, 8.0), out))
    wait_for_partial(proc, out)
    for _ in range(100):  # the run's lock file may come and go meanwhile
        shutil.rmtree(out, ignore_errors=True)
        if not out.exists():
            break
        time.sleep(0.01)
    assert not out.exists()
    code, stdout, err = finish(proc)
    assert code == 1, err
    assert one_line(err) == f"{out / 'trace.h5'}: cannot write the trace: No such file or directory"
    assert not out.exists()


def test_ctrl_c_before_the_first_record_leaves_nothing(tmp_path, monkeypatch):
    """An interrupt while the run starts (the partial file exists, nothing is recorded yet)."""
    from typer.testing import CliRunner

    import lcons.runner
    from lcons.cli import app

    def interrupted(problem, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(lcons.runner, "simulate", interrupted)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", str(scenario(tmp_path, 1.0)), "-o", str(out)])
    assert result.exit_code == 130
    assert one_line(result.stderr) == f"{out / 'trace.h5'}: interrupted (SIGINT) before the first record; nothing written"
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_stop_signal_while_a_finished_run_is_saved_keeps_the_trace(tmp_path, procs):
    """SIGTERM while the run record is being written (here: a slow git) must not lose the run."""
    bin_dir, marker = tmp_path / "bin", tmp_path / "in-git"
    bin_dir.mkdir()
    (bin_dir / "git").write_text(f"#!/bin/sh\ntouch {marker}\nsleep 2\nexit 1\n")
    (bin_dir / "git").chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")
    out = tmp_path / "out"
    procs.append(proc := start(scenario(tmp_path, 0.2), out, env=env))
    deadline = time.monotonic() + WAIT_S
    while not marker.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    code, stdout, err = finish(proc)
    assert code == 128 + signal.SIGTERM
    assert "completed: reached t = 0.2 s" in stdout
    assert one_line(err) == f"{out / 'trace.h5'}: stopped (SIGTERM) after the trace was written"
    assert read_trace(out / "trace.h5").attrs["status"] == "completed"
    assert sorted(p.name for p in out.iterdir()) == ["trace.h5"]


#: the fixed-step loop with a record every 10^7 steps; the adaptive one with steps of at most 1 ms
#: and a record every 10^4 s
SPARSE = {"fixed": ("output: {every: 10}", "output: {every: 10000000}"),
          "adaptive": ("method: rkmk4, dt: 0.001,", "method: rkmk-dop853, rtol: 1.0e-8, max_step: 0.001,")}


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("loop", sorted(SPARSE))
def test_a_stop_signal_is_prompt_between_sparse_records_of_a_compiled_run(tmp_path, procs, loop):
    """The compiled fixed-step and adaptive loops run many steps in one call, which holds the main
    thread where signals are handled: calls are bounded (~0.1 s), so a run whose next record is hours
    away still stops within a second, keeping what it recorded."""
    cfg = tmp_path / "sparse.yaml"
    text = SCENARIO.replace("T_FINAL", "100000.0").replace("backend: numpy", "backend: compiled")
    if loop == "adaptive":
        text = text.replace("output: {every: 10}", "output: {dt: 10000.0}")
    cfg.write_text(text.replace(*SPARSE[loop]))
    # the kernels compiled (into numba's cache) first: the signal must land in the integration
    short = ["integrator.t_final=0.01", "output.dt=0.005" if loop == "adaptive" else "output.every=5"]
    assert simulate(load_scenario(cfg, short).problem).status == "completed"
    out = tmp_path / "out"
    procs.append(proc := start(cfg, out))
    wait_for_partial(proc, out)
    # inside the first record interval (10^7 steps: 10-30 s), after the kernels load from the cache (~0.6 s,
    # over 1 s on a loaded machine: a signal then stops the run before its first record, with no line)
    time.sleep(3.0)
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code, stdout, err = finish(proc)
    assert time.monotonic() - sent < 5.0
    assert code == 128 + signal.SIGTERM, err
    assert "interrupted (SIGTERM) after t = 0 s" in stdout
    trace = read_trace(out / "trace.h5")
    assert trace.attrs["status"] == "interrupted" and len(trace["time"]) == 1
