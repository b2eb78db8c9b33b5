"""benchmarks/parity_figure.py: the side-by-side table of ours against a peer's per-update CSV."""

import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(REPO, "benchmarks", "parity_figure.py")


def test_table_has_9_iteration_means_and_dash_past_a_short_run(tmp_path):
    # A report folder's train histories: MAPPO to 20k env steps, MADDPG stopped at 5k.
    rows = ["task,algo,seed,env_steps,value"]
    for seed in (0, 1):
        rows += [f"walker2d_2x3,MAPPO,{seed},{1000 * (i + 1)},{i + seed}" for i in range(20)]
        rows += [f"walker2d_2x3,MADDPG,{seed},{1000 * (i + 1)},-1" for i in range(5)]
    (tmp_path / "s_train_histories.csv").write_text("\n".join(rows) + "\n")
    peer = tmp_path / "peer.csv"
    peer.write_text("env_steps,seed_1\n" + "".join(f"{1000 * (i + 1)},{2 * i}\n" for i in range(20)))
    out = subprocess.run(
        [sys.executable, SCRIPT, str(tmp_path), "--study", "s", "--task", "walker2d_2x3",
         "--official-csv", str(peer), "--at", "3000", "10000", "--out", str(tmp_path / "f.png")],
        capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    # 10k is index 9; 9 around it are indices 5..13: peer 2 * 9 = 18, MAPPO seeds' mean
    # 9.5; MADDPG stopped at 5k, so it has no value at 10k.
    assert "| 10,000 | 18.0 | 9.5 | - |" in out.stdout
    assert "| 3,000 | 6.0 | 3.5 | -1.0 |" in out.stdout  # indices 0..6 around index 2
    assert (tmp_path / "f.png").stat().st_size > 0
