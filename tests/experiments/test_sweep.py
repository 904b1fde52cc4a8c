"""Sweep runner: atomic trial folders, resume, crash records, SIGKILL safety, executors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from online_gpis.config import ConfigError
from online_gpis.experiments.sweep import (
    SWEEP_JSON,
    TrialSpec,
    execute_trial,
    make_trials,
    resolve_trial_fn,
    run_sweep,
)
from online_gpis.experiments.table import DamagedTrials, collect

# Summary fields that legitimately differ between otherwise identical runs.
VOLATILE = {"wall_s", "finished_at", "host", "pid", "summary_sha256"}


def _sweep_root(out_dir: Path) -> Path:
    # out_dir is <out>/<task>/<method>/.tmp-seed-NNN-xxxx
    return out_dir.parents[2]


def _count_call(spec: TrialSpec, out_dir: Path) -> None:
    calls = _sweep_root(out_dir) / "calls"
    calls.mkdir(exist_ok=True)
    name = f"{spec.task}_{spec.method}_{spec.seed}_{uuid.uuid4().hex}"
    (calls / name).write_text("")


def calls_by_key(out: Path) -> dict[tuple[str, str, int], int]:
    counts: dict[tuple[str, str, int], int] = {}
    for p in (out / "calls").glob("*"):
        task, method, seed, _ = p.name.split("_")
        k = (task, method, int(seed))
        counts[k] = counts.get(k, 0) + 1
    return counts


def _write_trial(spec: TrialSpec, out_dir: Path) -> dict:
    """Deterministic files and result for ``spec``."""
    (out_dir / "config.json").write_text(json.dumps(spec.to_dict(), sort_keys=True))
    steps = 10 + spec.seed
    rows = "\n".join(f"{i},{0.5 * i}" for i in range(steps))
    (out_dir / "steps.csv").write_text("step,cost\n" + rows + "\n")
    return {
        "success": spec.seed % 3 != 0,
        "steps": steps,
        "wall_s": 0.0,
        "task": spec.task,
        "method": spec.method,
        "seed": spec.seed,
    }


def counting_trial(spec: TrialSpec, out_dir: Path) -> dict:
    """Deterministic trial that counts its calls."""
    _count_call(spec, out_dir)
    return _write_trial(spec, out_dir)


def crashing_trial(spec: TrialSpec, out_dir: Path) -> dict:
    """Raises for seed 1, like :func:`counting_trial` otherwise."""
    _count_call(spec, out_dir)
    if spec.seed == 1:
        raise ValueError(f"boom in {spec.key}")
    return _write_trial(spec, out_dir)


def bad_result_trial(spec: TrialSpec, out_dir: Path) -> dict:
    return {"steps": 3}  # no "success"


def _tree(out: Path) -> dict[str, object]:
    """Relative path -> content of every trial file (summaries without volatile keys)."""
    files: dict[str, object] = {}
    for p in sorted(out.glob("*/*/seed-*/**/*")):
        if not p.is_file():
            continue
        rel = str(p.relative_to(out))
        if p.name == "summary.json":
            s = json.loads(p.read_text())
            files[rel] = {k: v for k, v in s.items() if k not in VOLATILE}
        else:
            files[rel] = p.read_bytes()
    return files


def test_trial_spec_key_and_validation() -> None:
    t = TrialSpec("peg-t", "gpis", 3)
    assert t.key == "peg-t/gpis/seed-003"
    assert TrialSpec.from_dict(t.to_dict()) == t
    with pytest.raises(ConfigError):
        TrialSpec("peg/t", "gpis", 0)
    with pytest.raises(ConfigError):
        TrialSpec("peg-t", "gpis", -1)
    with pytest.raises(ConfigError):
        TrialSpec("peg-t", "gpis", 0, ("no-equals",))
    grid = make_trials(["a", "b"], ["m", "n"], 3)
    assert len(grid) == 12 and len(set(grid)) == 12
    # seed-major: every (task, method) cell gets seed 0 before any gets seed 1
    assert [t.seed for t in grid[:4]] == [0, 0, 0, 0] and grid[4].seed == 1
    assert [(t.task, t.method) for t in grid[:4]] == [("a", "m"), ("a", "n"), ("b", "m"), ("b", "n")]


def test_resolve_trial_fn_by_name() -> None:
    fn = resolve_trial_fn("test_sweep:counting_trial")
    assert fn.__name__ == "counting_trial"
    with pytest.raises(ValueError):
        resolve_trial_fn("no_colon")


def test_atomic_write_and_resume(tmp_path: Path) -> None:
    trials = make_trials(["peg-t"], ["gpis", "tampc"], 3)
    rows = run_sweep(trials, tmp_path, trial_fn=counting_trial, progress=False)
    assert [r["key"] for r in rows] == [t.key for t in trials]
    assert all(r["status"] == "ok" for r in rows)
    for t in trials:
        d = tmp_path / t.key
        assert (d / "summary.json").is_file()
        assert (d / "steps.csv").is_file()
    assert not list(tmp_path.glob("*/*/.tmp-*"))
    assert sum(calls_by_key(tmp_path).values()) == 6

    before = _tree(tmp_path)
    again = run_sweep(trials, tmp_path, trial_fn=counting_trial, progress=False)
    assert sum(calls_by_key(tmp_path).values()) == 6  # nothing re-ran
    assert again == rows
    assert _tree(tmp_path) == before

    meta = json.loads((tmp_path / SWEEP_JSON).read_text())
    assert len(meta["trials"]) == 6
    assert len(meta["invocations"]) == 2
    assert meta["invocations"][1]["n_skipped"] == 6
    assert "python" in meta["invocations"][0]["versions"]
    csv_lines = (tmp_path / "trials.csv").read_text().splitlines()
    assert csv_lines[0].startswith("key,task,method,seed,status,success,steps,wall_s")
    assert len(csv_lines) == 7

    # A larger sweep in the same folder runs only the new trials.
    more = make_trials(["peg-t"], ["gpis", "tampc"], 4)
    run_sweep(more, tmp_path, trial_fn=counting_trial, progress=False)
    assert sum(calls_by_key(tmp_path).values()) == 8
    assert len(collect(tmp_path)) == 8


def test_conflicting_overrides_refused(tmp_path: Path) -> None:
    run_sweep([TrialSpec("peg-t", "gpis", 0)], tmp_path, trial_fn=counting_trial, progress=False)
    with pytest.raises(ConfigError, match="overrides"):
        run_sweep(
            [TrialSpec("peg-t", "gpis", 0, ("mppi.horizon=5",))],
            tmp_path,
            trial_fn=counting_trial,
            progress=False,
        )
    with pytest.raises(ConfigError, match="share the folder"):
        run_sweep(
            [TrialSpec("peg-t", "gpis", 1), TrialSpec("peg-t", "gpis", 1, ("a=1",))],
            tmp_path,
            trial_fn=counting_trial,
            progress=False,
        )


def test_crash_recorded_and_sweep_continues(tmp_path: Path) -> None:
    trials = make_trials(["rope"], ["gpis"], 3)
    rows = run_sweep(trials, tmp_path, trial_fn=crashing_trial, progress=False)
    status = {r["seed"]: r["status"] for r in rows}
    assert status == {0: "ok", 1: "error", 2: "ok"}
    err = rows[1]
    assert "ValueError: boom in rope/gpis/seed-001" in err["error"]
    assert "Traceback" in err["traceback"] and "crashing_trial" in err["traceback"]
    d = tmp_path / "rope/gpis/seed-001"
    assert "boom" in (d / "error.txt").read_text()
    assert json.loads((d / "summary.json").read_text())["status"] == "error"
    # An error is finished: it is not retried (unless retry_errors, see below).
    run_sweep(trials, tmp_path, trial_fn=crashing_trial, progress=False)
    assert sum(calls_by_key(tmp_path).values()) == 3


def test_result_without_required_keys_is_an_error(tmp_path: Path) -> None:
    s = execute_trial(TrialSpec("peg-u", "gpis", 0), tmp_path, bad_result_trial)
    assert s["status"] == "error" and "success" in s["error"]


def test_stale_tmp_removed_and_ignored(tmp_path: Path) -> None:
    from online_gpis.experiments.sweep import TMP_MARKER

    run_sweep([TrialSpec("peg-i", "gpis", 1)], tmp_path, trial_fn=counting_trial, progress=False)
    stale = tmp_path / "peg-i/gpis/.tmp-seed-000-deadbeef"  # as a killed sweep leaves it
    stale.mkdir(parents=True)
    (stale / TMP_MARKER).write_text("")
    (stale / "summary.json").write_text(json.dumps({"task": "peg-i", "method": "gpis"}))
    theirs = tmp_path / "peg-i/gpis/.tmp-edits"  # a .tmp- folder the sweep did not make
    theirs.mkdir()
    (theirs / "a.txt").write_text("keep")
    assert len(collect(tmp_path)) == 1  # a .tmp folder never counts
    run_sweep([TrialSpec("peg-i", "gpis", 0)], tmp_path, trial_fn=counting_trial, progress=False)
    assert not stale.exists()
    assert (theirs / "a.txt").read_text() == "keep"
    assert len(collect(tmp_path)) == 2


@pytest.mark.slow
def test_two_workers_match_one_worker(tmp_path: Path) -> None:
    trials = make_trials(["peg-u"], ["gpis", "tampc"], 2)
    one = tmp_path / "one"
    two = tmp_path / "two"
    run_sweep(trials, one, trial_fn=crashing_trial, workers=1, progress=False)
    rows = run_sweep(trials, two, trial_fn=crashing_trial, workers=2, progress=False)
    assert [r["key"] for r in rows] == [t.key for t in trials]
    assert _tree(one) == _tree(two)
    pids = {json.loads((two / t.key / "summary.json").read_text())["pid"] for t in trials}
    assert os.getpid() not in pids  # ran in worker processes


SLOW_TRIAL = '''
import json, time
from pathlib import Path

def slow_trial(spec, out_dir):
    """Writes part1, sleeps, writes part2: a kill in between leaves a half trial."""
    out_dir = Path(out_dir)
    calls = out_dir.parents[2] / "calls"
    calls.mkdir(exist_ok=True)
    (calls / f"{spec.task}_{spec.method}_{spec.seed}_{out_dir.name}").write_text("")
    (out_dir / "part1.txt").write_text("1")
    time.sleep(0.4)
    (out_dir / "part2.txt").write_text("2")
    return {"success": True, "steps": spec.seed, "wall_s": 0.4}
'''


@pytest.mark.slow
def test_sigkill_halfway_loses_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    helper = tmp_path / "helper"
    helper.mkdir()
    (helper / "slow_helper.py").write_text(textwrap.dedent(SLOW_TRIAL))
    out = tmp_path / "out"
    n = 8
    script = textwrap.dedent(
        f"""
        from online_gpis.experiments.sweep import make_trials, run_sweep
        run_sweep(make_trials(["peg-t"], ["gpis"], {n}), {str(out)!r},
                  trial_fn="slow_helper:slow_trial", progress=False)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(helper), OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list(out.glob("*/*/seed-*/summary.json"))) < 2:
            assert proc.poll() is None, "sweep exited before it could be killed"
            assert time.monotonic() < deadline, "sweep made no progress"
            time.sleep(0.02)
        time.sleep(0.2)  # land inside a trial
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    finished = sorted(p.parent for p in out.glob("*/*/seed-*/summary.json"))
    assert 2 <= len(finished) < n
    for d in finished:  # every finished trial is whole
        assert (d / "part1.txt").read_text() == "1"
        assert (d / "part2.txt").read_text() == "2"
    assert not [d for d in out.glob("*/*/seed-*") if not (d / "summary.json").exists()]
    half = list(out.glob("*/*/.tmp-*"))
    assert len(half) == 1 and (half[0] / "part1.txt").exists()  # the kill hit a trial
    assert len(collect(out, write_csv=False)) == len(finished)
    first_keys = {d.name for d in finished}

    monkeypatch.syspath_prepend(str(helper))
    rows = run_sweep(
        make_trials(["peg-t"], ["gpis"], n), out, trial_fn="slow_helper:slow_trial",
        progress=False,
    )
    assert [r["status"] for r in rows] == ["ok"] * n
    assert not list(out.glob("*/*/.tmp-*"))
    counts = calls_by_key(out)
    for d in finished:  # finished before the kill: never re-run
        assert counts[("peg-t", "gpis", int(d.name.split("-")[1]))] == 1
    assert sum(counts.values()) <= n + 1  # at most the one trial the kill interrupted re-ran
    assert len(collect(out)) == n
    assert first_keys < {f"seed-{i:03d}" for i in range(n)}


def _handler_trial(spec: TrialSpec, out_dir: Path) -> dict:
    signal.signal(signal.SIGTERM, _user_handler)
    return _write_trial(spec, out_dir)


def _user_handler(signum: int, frame: object) -> None:  # pragma: no cover - never signalled
    pass


def test_sweep_restores_sigterm_but_keeps_a_handler_set_meanwhile(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        run_sweep(make_trials(["peg-t"], ["gpis"], 1), tmp_path / "a", trial_fn=counting_trial,
                  progress=False)
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        run_sweep(make_trials(["peg-t"], ["gpis"], 1), tmp_path / "b", trial_fn=_handler_trial,
                  progress=False)
        assert signal.getsignal(signal.SIGTERM) is _user_handler
    finally:
        signal.signal(signal.SIGTERM, before)


HANGING_TRIAL = '''
import os, time
from pathlib import Path

def hanging_trial(spec, out_dir):
    """Records its worker's pid, then runs far longer than the test waits."""
    pids = Path(out_dir).parents[2] / "pids"
    pids.mkdir(exist_ok=True)
    (pids / str(os.getpid())).write_text("")
    time.sleep(60)
    return {"success": True, "steps": 1, "wall_s": 60.0}
'''


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")  # a zombie has exited


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
@pytest.mark.slow
def test_killing_the_sweep_stops_its_workers(tmp_path: Path, sig: signal.Signals) -> None:
    """Only the sweep process is signalled (not its group): no worker may go on running trials."""
    helper = tmp_path / "helper"
    helper.mkdir()
    (helper / "hang_helper.py").write_text(textwrap.dedent(HANGING_TRIAL))
    out = tmp_path / "out"
    script = textwrap.dedent(
        f"""
        from online_gpis.experiments.sweep import make_trials, run_sweep
        run_sweep(make_trials(["peg-t"], ["gpis"], 6), {str(out)!r},
                  trial_fn="hang_helper:hanging_trial", workers=2, progress=False)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(helper), OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "pids").glob("*"))) < 2:
            assert proc.poll() is None, "sweep exited early"
            assert time.monotonic() < deadline, "workers never started"
            time.sleep(0.05)
        workers = [int(p.name) for p in (out / "pids").glob("*")]
        assert all(_alive(pid) for pid in workers)
        proc.send_signal(sig)
        proc.wait(timeout=15)
        deadline = time.monotonic() + 5
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [pid for pid in workers if _alive(pid)], "a worker outlived the sweep"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
    if sig == signal.SIGTERM:  # a clean exit: the sweep's records are written
        assert proc.returncode == 128 + signal.SIGTERM
        runs = json.loads((out / "sweep.json").read_text())["invocations"]
        assert runs[-1]["finished_at"] is not None and runs[-1]["n_run"] == 0
    assert not list(out.glob("*/*/seed-*"))  # no trial finished or half-written in place
    assert len(list((out / "pids").glob("*"))) == 2  # no worker took a further trial


@pytest.mark.slow
@pytest.mark.timeout(300)  # ~10 s alone; Ray starts slowly on a loaded 2-core machine
def test_ray_executor_same_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'online-gpis[ray]')")
    # Ray workers import this test module by name, so put its folder on their path.
    here = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))
    trials = make_trials(["peg-u"], ["gpis", "tampc"], 2)
    local = tmp_path / "local"
    run_sweep(trials, local, trial_fn=crashing_trial, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        rows = run_sweep(
            trials, tmp_path / "ray", trial_fn=crashing_trial, executor="ray", progress=False
        )
        assert ray.is_initialized()  # a session the caller started is left running
    finally:
        ray.shutdown()
    assert [r["key"] for r in rows] == [t.key for t in trials]
    assert _tree(local) == _tree(tmp_path / "ray")
    meta = json.loads((tmp_path / "ray" / SWEEP_JSON).read_text())
    assert meta["invocations"][-1]["executor"]["name"] == "ray"


def test_unknown_executor(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown executor"):
        run_sweep(
            [TrialSpec("peg-t", "gpis", 0)], tmp_path, trial_fn=counting_trial,
            executor="dask", progress=False,
        )


def test_resume_redoes_damaged_trials_only(tmp_path: Path) -> None:
    trials = make_trials(["peg-t"], ["gpis"], 3)
    run_sweep(trials, tmp_path, trial_fn=counting_trial, progress=False)
    s = json.loads((tmp_path / "peg-t/gpis/seed-000/summary.json").read_text())
    assert set(s["files"]) == {"config.json", "steps.csv"}  # the folder can check itself
    steps = tmp_path / "peg-t/gpis/seed-000/steps.csv"
    steps.write_text(steps.read_text()[:20])  # truncated
    (tmp_path / "peg-t/gpis/seed-001/summary.json").write_text('{"task": "peg-t", ')
    cfg = tmp_path / "peg-t/gpis/seed-002/config.json"
    cfg.write_text(cfg.read_text().replace("peg-t", "peg-u"))  # same size, other content
    with pytest.raises(DamagedTrials) as e:
        collect(tmp_path)
    assert len(e.value.damaged) == 3 and "seed-000: steps.csv has 20 bytes" in str(e.value)
    assert "seed-002: config.json does not match its checksum" in str(e.value)
    lines: list[str] = []
    rows = run_sweep(trials, tmp_path, trial_fn=counting_trial, progress=False, report=lines.append)
    assert len(lines) == 3 and all(ln.startswith("sweep: redoing damaged trial ") for ln in lines)
    assert calls_by_key(tmp_path) == {("peg-t", "gpis", s): 2 for s in range(3)}
    assert [r["status"] for r in rows] == ["ok"] * 3 and len(collect(tmp_path)) == 3
    assert not list(tmp_path.glob("*/*/.tmp-*"))
    meta = json.loads((tmp_path / SWEEP_JSON).read_text())
    assert len(meta["invocations"][-1]["redone_damaged"]) == 3


def test_retry_errors_reruns_only_error_trials(tmp_path: Path) -> None:
    trials = make_trials(["rope"], ["gpis"], 3)
    run_sweep(trials, tmp_path, trial_fn=crashing_trial, progress=False)
    rows = run_sweep(trials, tmp_path, trial_fn=counting_trial, progress=False, retry_errors=True)
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert calls_by_key(tmp_path) == {("rope", "gpis", 0): 1, ("rope", "gpis", 1): 2, ("rope", "gpis", 2): 1}
    assert not (tmp_path / "rope/gpis/seed-001/error.txt").exists()
    assert not list(tmp_path.glob("*/*/.tmp-*"))


class _Validated:
    """A TrialRunner that refuses seed 2 in its grid check."""

    def run(self, spec: TrialSpec, out_dir: Path) -> dict:
        return _write_trial(spec, out_dir)

    def validate(self, trials, devices: bool = True) -> None:
        if any(t.seed == 2 for t in trials):
            raise ConfigError("seed 2 is refused")


_validated_trial = _Validated()
NOT_A_RUNNER = 3


def test_grid_is_validated_before_anything_is_written(tmp_path: Path) -> None:
    from online_gpis.experiments.run import run_trial
    from online_gpis.experiments.sweep import TrialRunner

    assert isinstance(_validated_trial, TrialRunner) and not callable(_validated_trial)
    assert isinstance(run_trial, TrialRunner)  # the default runner checks its grid too
    assert isinstance(resolve_trial_fn("test_sweep:_validated_trial"), _Validated)
    out = tmp_path / "res"
    with pytest.raises(ConfigError, match="seed 2 is refused"):
        run_sweep(make_trials(["a"], ["m"], 3), out, trial_fn=_validated_trial, progress=False)
    assert not out.exists()
    run_sweep(make_trials(["a"], ["m"], 2), out, trial_fn=_validated_trial, progress=False)
    assert len(collect(out)) == 2
    with pytest.raises(TypeError, match="neither a TrialRunner nor callable"):
        resolve_trial_fn("test_sweep:NOT_A_RUNNER")


def test_a_second_sweep_on_a_locked_folder(tmp_path: Path) -> None:
    import fcntl

    from online_gpis.experiments.sweep import SweepBusy

    with (tmp_path / ".sweep.lock").open("w") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SweepBusy, match="another sweep is running"):
            run_sweep([TrialSpec("a", "m", 0)], tmp_path, trial_fn=counting_trial, progress=False)
    assert issubclass(SweepBusy, ConfigError) and issubclass(SweepBusy, RuntimeError)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".sweep.lock"]


def test_damaged_sweep_json_is_named(tmp_path: Path) -> None:
    run_sweep([TrialSpec("a", "m", 0)], tmp_path, trial_fn=counting_trial, progress=False)
    (tmp_path / SWEEP_JSON).write_text('{"trials": [')
    with pytest.raises(ConfigError, match=f"{tmp_path / SWEEP_JSON} is damaged"):
        run_sweep([TrialSpec("a", "m", 0)], tmp_path, trial_fn=counting_trial, progress=False)


def test_recorded_command_names_the_program_relative_to_the_working_folder(tmp_path) -> None:
    from online_gpis.experiments.sweep import _command

    inside = str(tmp_path / ".venv" / "bin" / "online-gpis")
    assert _command([inside, "sweep", "--trials", "3"], str(tmp_path)) == [
        os.path.join(".venv", "bin", "online-gpis"), "sweep", "--trials", "3"]
    # a program outside the working folder, or given relative, is kept as it was
    assert _command(["/usr/bin/online-gpis", "sweep"], str(tmp_path))[0] == "/usr/bin/online-gpis"
    assert _command(["online-gpis", "run"], str(tmp_path)) == ["online-gpis", "run"]
    assert _command([], str(tmp_path)) == []


def test_sweep_writes_only_into_its_own_folder(tmp_path: Path) -> None:
    from online_gpis.experiments.sweep import TMP_MARKER, WRITTEN_BY

    mine = tmp_path / "notes"
    (mine / "a/b/.tmp-edits").mkdir(parents=True)
    (mine / "a/b/.tmp-edits/x.txt").write_text("keep")
    with pytest.raises(ConfigError, match="is not a sweep folder"):
        run_sweep([TrialSpec("a", "b", 0)], mine, trial_fn=counting_trial, progress=False)
    assert sorted(str(p.relative_to(mine)) for p in mine.rglob("*")) == [
        "a", "a/b", "a/b/.tmp-edits", "a/b/.tmp-edits/x.txt"]
    out = tmp_path / "res"
    run_sweep([TrialSpec("a", "b", 0)], out, trial_fn=counting_trial, progress=False)
    assert json.loads((out / SWEEP_JSON).read_text())["written_by"] == WRITTEN_BY
    assert (out / "a/b/seed-000" / TMP_MARKER).is_file()  # made by the sweep: its marker
    (out / "trials.csv").write_text("my,own,table\n")
    with pytest.raises(ConfigError, match="trials.csv was not written by online-gpis"):
        run_sweep([TrialSpec("a", "b", 1)], out, trial_fn=counting_trial, progress=False)
    assert (out / "trials.csv").read_text() == "my,own,table\n"
    assert not (out / "a/b/seed-001").exists()


def test_address_without_ray_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "res"
    with pytest.raises(ConfigError, match="only for --executor ray"):
        run_sweep([TrialSpec("a", "b", 0)], out, trial_fn=counting_trial, address="x:1", progress=False)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="nothing answers there"):
        run_sweep([TrialSpec("a", "b", 0)], out, trial_fn=counting_trial, executor="ray",
                  address="127.0.0.1:1", progress=False)
    assert time.perf_counter() - t0 < 10 and not out.exists()
