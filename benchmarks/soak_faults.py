"""Fault soak: a run survives a killed env runner, SIGTERM, a truncated checkpoint and
resume, with every iteration logged once.

Runs ``rllib train file`` (tuned_examples/mappg_spread.yaml, two remote env runners;
``--quick``: a tiny Spread-3 config with one runner) as a subprocess and, in turn:

1. SIGKILLs one env runner process after the first checkpoint (RLlib restarts it);
2. SIGTERMs the driver after the second checkpoint (expects exit 143 and the resume
   hint);
3. truncates the newest checkpoint's actor weights;
4. resumes with ``--resume`` (expects the fall back to the checkpoint before it and
   exit 0 at the stop criterion).

Then it checks result.json and progress.csv: iterations 1..stop, each once, and
prints a table of what happened and how long each step took.

    python benchmarks/soak_faults.py                 # tuned example, ~40 iterations
    python benchmarks/soak_faults.py --quick --json /tmp/faults.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Dict, List, Optional

import yaml

from rllib_mappg.experiment_files import load_experiment_file

ROOT = Path(__file__).resolve().parents[1]
TUNED = ROOT / "tuned_examples" / "mappg_spread.yaml"
QUICK = textwrap.dedent("""\
    faults:
      run: MAPPG
      env: mpe
      stop: {training_iteration: 16}
      config:
        env_config: {scenario: simple_spread_v3, N: 3}
        seed: 0
        train_batch_size_per_learner: 400
        num_epochs: 1
        aux_interval: 2
        aux_epochs: 1
        num_env_runners: 1
        num_envs_per_env_runner: 4
        num_cpus_per_env_runner: 0.5
        model_config: {hidden: [16], gru_hidden: 16, input_size: 16}
    """)


def _experiment(quick: bool, iterations: int) -> str:
    if quick:
        return QUICK
    (name, exp), = load_experiment_file(TUNED).items()
    exp["stop"] = {"training_iteration": iterations}
    return yaml.safe_dump({"faults": exp})


def _env() -> Dict[str, str]:
    # Save Tune's experiment state at every step so a kill lands after a saved state.
    return {**os.environ, "OMP_NUM_THREADS": "1", "RAY_ADDRESS": "local",
            "TUNE_GLOBAL_CHECKPOINT_S": "0"}


def _rows(trial: Optional[Path]) -> List[dict]:
    if trial is None or not (trial / "result.json").is_file():
        return []
    out = []
    for line in (trial / "result.json").read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


def _trial(storage: Path) -> Optional[Path]:
    found = [p for p in (storage / "faults").glob("MAPPG_*") if p.is_dir()]
    return found[0] if found else None


def _session_pids(sid: int) -> List[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path("/proc", entry, "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                pids.append(int(entry))
    return pids


def _runner_pids(sid: int) -> List[int]:
    pids = []
    for pid in _session_pids(sid):
        try:
            cmd = Path("/proc", str(pid), "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "EnvRunner" in cmd:
            pids.append(pid)
    return pids


def _end(proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 30
    while _session_pids(proc.pid) and time.monotonic() < deadline:
        for pid in _session_pids(proc.pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.2)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pass


def _wait_for(pred, proc: subprocess.Popen, timeout: float, what: str) -> float:
    start = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            raise SystemExit(f"run ended (exit {proc.returncode}) before {what}")
        if time.monotonic() - start > timeout:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.05)
    return time.monotonic() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Tiny config (about a minute)")
    parser.add_argument("--iterations", type=int, default=40, help="Stop after (40)")
    parser.add_argument("--checkpoint-freq", type=int, default=4)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="soak_faults_"))
    exp = work / "exp.yaml"
    exp.write_text(_experiment(args.quick, args.iterations))
    stop = int(yaml.safe_load(exp.read_text())["faults"]["stop"]["training_iteration"])
    storage = work / "runs"
    rllib = str(Path(sys.executable).with_name("rllib"))
    cmd = [rllib, "train", "file", str(exp), "--storage-path", str(storage),
           "--checkpoint-freq", str(args.checkpoint_freq)]
    freq = args.checkpoint_freq
    steps: List[Dict[str, object]] = []
    t0 = time.monotonic()

    log1 = work / "first.log"
    proc = subprocess.Popen(cmd, stdout=log1.open("w"), stderr=subprocess.STDOUT, env=_env(),
                            start_new_session=True)
    try:
        def past(n):
            return lambda: any(r["training_iteration"] > n for r in _rows(_trial(storage)))

        _wait_for(past(freq), proc, 600, "the first checkpoint")
        runners = _runner_pids(proc.pid)
        if not runners:
            raise SystemExit("no env runner process found to kill")
        before = len(_rows(_trial(storage)))
        os.kill(runners[0], signal.SIGKILL)
        took = _wait_for(lambda: len(_rows(_trial(storage))) >= before + 2, proc, 600,
                         "two iterations after the runner was killed")
        steps.append({"fault": "SIGKILL one env runner", "outcome": "training went on",
                      "seconds": round(took, 1)})

        _wait_for(past(2 * freq), proc, 600, "the second checkpoint")
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=300)
        text = log1.read_text()
        hint = "plus --resume" in text
        steps.append({"fault": "SIGTERM the driver", "outcome": f"exit {code}, resume hint "
                      f"{'printed' if hint else 'MISSING'}", "seconds": round(time.monotonic() - sent, 1)})
        if code != 143 or not hint:
            raise SystemExit(f"SIGTERM: exit {code}, log tail:\n{text[-2000:]}")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        _end(proc)

    trial = _trial(storage)
    logged_before = [r["training_iteration"] for r in _rows(trial)]
    checkpoints = sorted(trial.glob("checkpoint_*"))
    weights = sorted(checkpoints[-1].glob("learner_group/learner/rl_module/*/module_state*"))[0]
    weights.write_bytes(weights.read_bytes()[:16])
    steps.append({"fault": f"truncate {checkpoints[-1].name}/{weights.relative_to(checkpoints[-1])}",
                  "outcome": f"{len(logged_before)} iterations logged before", "seconds": 0.0})

    log2 = work / "resumed.log"
    start = time.monotonic()
    proc = subprocess.Popen(cmd + ["--resume"], stdout=log2.open("w"), stderr=subprocess.STDOUT,
                            env=_env(), start_new_session=True)
    try:
        code = proc.wait(timeout=1800)
    finally:
        _end(proc)
    text = log2.read_text()
    resumed = next((line for line in text.splitlines() if ": resuming " in line), "")
    steps.append({"fault": "--resume", "outcome": f"exit {code}; {resumed.split(': ', 1)[-1]}",
                  "seconds": round(time.monotonic() - start, 1)})

    rows = [r["training_iteration"] for r in _rows(trial)]
    with (trial / "progress.csv").open(newline="") as f:
        header, *csv_rows = list(csv.reader(f))
    csv_iters = [int(dict(zip(header, r))["training_iteration"]) for r in csv_rows]
    expected = list(range(1, stop + 1))
    ok = code == 0 and rows == expected and csv_iters == expected and "is damaged" in resumed
    print("| step | outcome | seconds |\n|---|---|---:|")
    for s in steps:
        print(f"| {s['fault']} | {s['outcome']} | {s['seconds']} |")
    print(f"\nresult.json iterations 1..{stop} once each: {rows == expected}; "
          f"progress.csv: {csv_iters == expected}; total {time.monotonic() - t0:.0f} s; "
          f"{'PASS' if ok else 'FAIL'}")
    if args.json:
        args.json.write_text(json.dumps({
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
            "quick": args.quick, "stop": stop, "checkpoint_freq": freq, "steps": steps,
            "result_iterations": rows, "csv_iterations": csv_iters, "pass": ok}, indent=2))
    if not ok:
        print(text[-3000:], file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
