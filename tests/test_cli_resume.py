"""`rllib train file --resume` after the driver was SIGKILLed mid-run.

The resumed trial must continue from its last checkpoint, its result.json and
progress.csv must hold every iteration once, and the aux cadence and t_k anneal must
go on as in an uninterrupted run.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Dict, List, Optional

import pytest

STOP_ITERS = 10
CKPT_FREQ = 3

# Tiny and deterministic in env steps per iteration (2 envs x 100 steps), so that the
# t_k anneal (over 2000 steps, i.e. these 10 iterations) gives the same md_beta sequence
# in every run; aux_interval 2 makes the aux cadence visible across the kill point.
EXPERIMENT = textwrap.dedent("""\
    resume-spread:
      run: MAPPG
      env: mpe
      stop:
        training_iteration: {stop}
      config:
        env_config: {{scenario: simple_spread_v3, N: 3}}
        seed: 0
        train_batch_size_per_learner: 200
        num_epochs: 1
        use_aux_phase: true
        aux_interval: 2
        aux_epochs: 1
        aux_critic_epochs: 1
        md_t_start: 1.0
        md_t_end: 0.1
        md_anneal_timesteps: 2000
        num_env_runners: 0
        num_envs_per_env_runner: 2
        model_config: {{hidden: [16]}}
    """).format(stop=STOP_ITERS)


def _env() -> Dict[str, str]:
    return {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        # Each run starts its own Ray instead of joining one found on this machine.
        "RAY_ADDRESS": "local",
        # Tune saves the experiment state (and copies result.json to the storage path)
        # at most every 10 s by default: longer than this whole run. Saving at every
        # step makes the storage copy current, so the test can SIGKILL right after an
        # iteration past a checkpoint, as happens in long real runs.
        "TUNE_GLOBAL_CHECKPOINT_S": "0",
    }


def _command(exp: Path, storage: Path) -> List[str]:
    exe = Path(sys.executable).with_name("rllib")
    return [str(exe), "train", "file", str(exp), "--storage-path", str(storage),
            "--checkpoint-freq", str(CKPT_FREQ)]


def _start(cmd: List[str], log: Path) -> subprocess.Popen:
    # A session of its own: Ray's workers set their own process groups, but all stay
    # in this session, which is how _end_session finds them.
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            env=_env(), start_new_session=True)


def _session_pids(sid: int) -> List[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path("/proc", entry, "stat").read_text()
        except OSError:
            continue
        # Fields after the parenthesised command name: state, ppid, pgrp, session, ...
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(entry))
    return pids


def _end_session(proc: subprocess.Popen) -> None:
    """SIGKILLs the process and everything left in its session (Ray's raylet, GCS and
    workers: SIGKILL gives the driver no chance to shut them down)."""
    deadline = time.monotonic() + 30
    while True:
        pids = _session_pids(proc.pid)
        if not pids:
            break
        assert time.monotonic() < deadline, f"processes of session {proc.pid} survive: {pids}"
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.2)
    proc.wait(timeout=30)


def _trial_dir(storage: Path) -> Optional[Path]:
    trials = [p for p in (storage / "resume-spread").glob("*") if p.is_dir()]
    assert len(trials) <= 1, trials
    return trials[0] if trials else None


def _json_rows(trial: Optional[Path]) -> List[dict]:
    if trial is None or not (trial / "result.json").is_file():
        return []
    rows = []
    for line in (trial / "result.json").read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            pass  # a line being written at the kill
    return rows


def _sequence(rows: List[dict]) -> List[tuple]:
    return [(r["training_iteration"], r["mappg"]["aux_phase_ran"], r["mappg"]["md_beta"])
            for r in rows]


def _csv_rows(trial: Path) -> List[Dict[str, str]]:
    with (trial / "progress.csv").open(newline="") as f:
        header, *rows = list(csv.reader(f))
    # Rows appended by a later writer with other columns would not line up.
    assert all(len(row) == len(header) for row in rows), [len(r) for r in rows]
    return [dict(zip(header, row)) for row in rows]


def _end_all(procs: List[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        _end_session(proc)


def _experiment_file(tmp_path: Path) -> Path:
    exp = tmp_path / "exp.yaml"
    exp.write_text(EXPERIMENT)
    return exp


def _without_tune_sync_race(log: str) -> str:
    """``log`` less Ray Tune 2.61's own race at a stop signal, where its syncer copies
    the driver's artifacts while Tune renames a temp state file there: Tune logs the
    copy's traceback at ERROR and then writes the experiment state anyway (the line
    after it says so). Only that block goes, and only if the state was written."""
    lines, out, i = log.splitlines(), [], 0
    while i < len(lines):
        if "Saving experiment state to storage at" in lines[i] and "failed with exception" in lines[i]:
            end = next((j for j in range(i + 1, len(lines))
                        if "Wrote the latest version of all result files and experiment state"
                        in lines[j]), None)
            if end is not None and "_pyarrow_fs_copy_files" in "\n".join(lines[i:end]):
                i = end
                continue
        out.append(lines[i])
        i += 1
    return "\n".join(out)


def _wait(proc: subprocess.Popen, timeout: float) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{proc.args} did not finish in {timeout} s")


def test_sigkilled_run_resumes_with_each_iteration_logged_once(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text(EXPERIMENT)
    ref_storage, storage = tmp_path / "reference", tmp_path / "killed"
    reference = _start(_command(exp, ref_storage), tmp_path / "reference.log")
    killed = _start(_command(exp, storage), tmp_path / "killed.log")
    procs = [reference, killed]
    try:
        # Kill once the storage copy of result.json shows an iteration after a
        # checkpoint and before the next one: those rows are the ones a restore re-runs.
        deadline, seen = time.monotonic() + 400, 0
        while True:
            trial = _trial_dir(storage)
            iters = [r["training_iteration"] for r in _json_rows(trial)]
            seen = iters[-1] if iters else 0
            if seen > CKPT_FREQ and seen % CKPT_FREQ and seen < STOP_ITERS:
                break
            assert killed.poll() is None, "run ended before it could be killed:\n" + \
                (tmp_path / "killed.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "no iteration past a checkpoint in time"
            time.sleep(0.02)
        os.killpg(killed.pid, signal.SIGKILL)
        _end_session(killed)
        # What the resume must keep: the iterations up to the checkpoint, once each.
        before = [r["training_iteration"] for r in _json_rows(trial)]
        assert before[: CKPT_FREQ] == list(range(1, CKPT_FREQ + 1)) and before[-1] >= seen

        resumed = _start(_command(exp, storage) + ["--resume"], tmp_path / "resumed.log")
        procs.append(resumed)
        code = _wait(resumed, 300)
        log = (tmp_path / "resumed.log").read_text()
        assert code == 0, log[-3000:]
        assert _wait(reference, 300) == 0, (tmp_path / "reference.log").read_text()[-3000:]
    finally:
        _end_all(procs)

    # Continued after the last checkpoint before the kill rather than starting over.
    printed = [int(line.split()[1]) for line in log.splitlines() if line.startswith("iter ")]
    start = printed[0] - 1
    assert start % CKPT_FREQ == 0 and CKPT_FREQ * (seen // CKPT_FREQ) <= start <= before[-1], \
        (seen, before, printed)
    assert printed == list(range(start + 1, STOP_ITERS + 1))

    expected = list(range(1, STOP_ITERS + 1))
    rows = _json_rows(trial)
    assert [r["training_iteration"] for r in rows] == expected
    csv_rows = _csv_rows(trial)
    assert [int(r["training_iteration"]) for r in csv_rows] == expected

    # Aux cadence and t_k as if uninterrupted: the same flags and md_beta by iteration.
    ref_rows = _json_rows(_trial_dir(ref_storage))
    assert _sequence(rows) == _sequence(ref_rows)
    assert [(int(r["training_iteration"]), float(r["mappg/aux_phase_ran"]),
             float(r["mappg/md_beta"])) for r in csv_rows] == _sequence(ref_rows)


def _kill_after(storage: Path, proc: subprocess.Popen, log: Path, min_iter: int) -> int:
    """SIGKILLs ``proc`` once result.json shows an iteration past ``min_iter`` that
    is not a checkpoint's; returns that iteration."""
    deadline = time.monotonic() + 400
    while True:
        iters = [r["training_iteration"] for r in _json_rows(_trial_dir(storage))]
        seen = iters[-1] if iters else 0
        if seen > min_iter and seen % CKPT_FREQ and seen < STOP_ITERS:
            break
        assert proc.poll() is None, "run ended before it could be killed:\n" + log.read_text()[-3000:]
        assert time.monotonic() < deadline, "no iteration past a checkpoint in time"
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    _end_session(proc)
    return seen


def _module_weights(checkpoint: Path) -> Path:
    files = sorted(checkpoint.glob("learner_group/learner/rl_module/shared_policy/module_state*"))
    assert files, sorted(str(p) for p in checkpoint.rglob("*"))
    return files[0]


def test_resume_falls_back_from_a_damaged_checkpoint_and_refuses_when_none_is_intact(tmp_path):
    exp = _experiment_file(tmp_path)
    storage = tmp_path / "run"
    first = _start(_command(exp, storage), tmp_path / "first.log")
    procs = [first]
    try:
        seen = _kill_after(storage, first, tmp_path / "first.log", 2 * CKPT_FREQ)
        trial = _trial_dir(storage)
        checkpoints = sorted(trial.glob("checkpoint_*"))
        assert len(checkpoints) >= 2, checkpoints
        before = (trial / "result.json").read_bytes()
        # The newest checkpoint truncated, and for now the one before it too.
        newest, older = _module_weights(checkpoints[-1]), _module_weights(checkpoints[-2])
        saved = older.read_bytes()
        for damaged in (newest, older):
            damaged.write_bytes(damaged.read_bytes()[:10])
        for c in checkpoints[:-2]:
            _module_weights(c).write_bytes(b"")

        refused = _start(_command(exp, storage) + ["--resume"], tmp_path / "refused.log")
        procs.append(refused)
        assert _wait(refused, 120) == 2
        message = (tmp_path / "refused.log").read_text()
        assert f"Checkpoint {checkpoints[-1]} is damaged: " \
               f"{newest.relative_to(checkpoints[-1])} has 10 bytes" in message, message[-2000:]
        assert "No intact checkpoint lies beside it" in message and "Nothing was changed" in message
        assert "Traceback" not in message
        assert (trial / "result.json").read_bytes() == before  # no row was cut

        older.write_bytes(saved)  # the one before the newest is intact again
        resumed = _start(_command(exp, storage) + ["--resume"], tmp_path / "resumed.log")
        procs.append(resumed)
        code = _wait(resumed, 300)
        log = (tmp_path / "resumed.log").read_text()
        assert code == 0, log[-3000:]
    finally:
        _end_all(procs)

    fallback_iter = int(json.loads((checkpoints[-2] / "rllib_mappg_manifest.json").read_text())
                        ["training_iteration"])
    assert f"resuming after iteration {fallback_iter}, from {checkpoints[-2].name}: " \
           f"{checkpoints[-1].name} is damaged" in log, log[-3000:]
    printed = [int(line.split()[1]) for line in log.splitlines() if line.startswith("iter ")]
    assert printed == list(range(fallback_iter + 1, STOP_ITERS + 1)), (seen, printed)
    rows = _json_rows(trial)
    assert [r["training_iteration"] for r in rows] == list(range(1, STOP_ITERS + 1))
    assert [int(r["training_iteration"]) for r in _csv_rows(trial)] == list(range(1, STOP_ITERS + 1))
    # The re-run iterations have the aux cadence and t_k of the first run's.
    first_rows = [json.loads(line) for line in before.decode().splitlines() if line.strip()]
    assert _sequence(rows)[: len(first_rows)] == _sequence(first_rows)


def test_sigterm_stops_like_ctrl_c_and_the_run_resumes(tmp_path):
    exp = _experiment_file(tmp_path)
    storage = tmp_path / "run"
    proc = _start(_command(exp, storage), tmp_path / "first.log")
    procs = [proc]
    try:
        deadline = time.monotonic() + 400
        while not [r for r in _json_rows(_trial_dir(storage)) if r["training_iteration"] > CKPT_FREQ]:
            assert proc.poll() is None and time.monotonic() < deadline, \
                (tmp_path / "first.log").read_text()[-3000:]
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        assert _wait(proc, 120) == 143
        log = _without_tune_sync_race((tmp_path / "first.log").read_text())
        assert "plus --resume" in log and "Traceback" not in log and "logging.cc" not in log, log[-3000:]
        resumed = _start(_command(exp, storage) + ["--resume"], tmp_path / "resumed.log")
        procs.append(resumed)
        assert _wait(resumed, 300) == 0, (tmp_path / "resumed.log").read_text()[-3000:]
    finally:
        _end_all(procs)
    rows = _json_rows(_trial_dir(storage))
    assert [r["training_iteration"] for r in rows] == list(range(1, STOP_ITERS + 1))


def test_a_second_writer_of_one_experiment_is_refused(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text(EXPERIMENT.replace(f"training_iteration: {STOP_ITERS}", "training_iteration: 1000"))
    storage = tmp_path / "run"
    first = _start(_command(exp, storage), tmp_path / "first.log")
    try:
        deadline = time.monotonic() + 120
        while not (storage / ".resume-spread.lock").is_file():
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        second = subprocess.run(_command(exp, storage), capture_output=True, text=True,
                                env=_env(), timeout=120)
        assert second.returncode == 2
        assert f"{storage / 'resume-spread'} is in use by pid {first.pid}" in second.stderr, second.stderr
        assert first.poll() is None  # the first run goes on
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
        _end_session(first)
