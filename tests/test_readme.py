"""README's commands stay runnable: CI runs them verbatim, the files they name exist."""

import re
from pathlib import Path

from rllib_mappg.cli import build_parser, load_experiments, train_file_experiments, validate_experiment

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def bash_blocks():
    return re.findall(r"```bash\n(.*?)```", README, flags=re.S)


def setup_commands():
    return [b.strip() for b in bash_blocks()[:2]]


def quick_start_command():
    section = README.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
    return block.strip()


def test_readme_install_test_and_quick_start_commands_are_what_ci_runs():
    """A new user runs the install line, then the quick start: the install must not
    train (or the quick start's folder would already exist), and CI runs all three
    verbatim, the quick start after the install whose venv it needs."""
    import shlex

    install_cmd, test_cmd = setup_commands()
    quick_cmd = quick_start_command()
    for cmd in (install_cmd, test_cmd):
        assert "\n" not in cmd and cmd.startswith("python3 -m venv .venv")
    assert install_cmd.endswith("&& rllib --version") and "rllib train" not in install_cmd
    assert "pytest" in test_cmd
    assert "\n" not in quick_cmd and quick_cmd.startswith("rllib train file ")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci and install_cmd in ci and quick_cmd in ci
    assert ci.index(install_cmd) < ci.index(quick_cmd)
    # CI empties the quick start's storage path first and looks for its checkpoint there.
    words = shlex.split(quick_cmd)
    storage = words[words.index("--storage-path") + 1]
    assert ci.index(f"rm -rf {storage}") < ci.index(install_cmd)
    assert ci.index(f"ls {storage}/*/*/checkpoint_* >/dev/null") > ci.index(quick_cmd)


def test_every_yaml_the_readme_names_exists_and_validates():
    names = set(re.findall(r"tuned_examples/[\w/]+\.yaml", README))
    assert "tuned_examples/mappg_spread_quick.yaml" in names
    for name in sorted(names):
        experiments = load_experiments(str(ROOT / name))
        for exp in experiments.values():
            validate_experiment(exp)


def test_every_train_file_command_of_the_readme_parses_and_validates(monkeypatch):
    """Each `rllib train file ...` line as the CLI reads it: file, --stop and --config
    (merged into the file's config), validated; only the run itself is left out."""
    import shlex

    monkeypatch.chdir(ROOT)
    commands = [c for block in bash_blocks() for c in block.replace("\\\n", " ").splitlines()
                if c.strip().startswith("rllib train file")]
    assert len(commands) >= 5
    for cmd in commands:
        words = shlex.split(cmd.split("&&")[0].split("#")[0])[1:]
        args = build_parser().parse_args(words)
        assert train_file_experiments(args), cmd


def test_cluster_walker_example_is_the_two_core_run_scaled_out():
    """Per-learner batch options shrink with num_learners so every update sees the
    same env steps in the same minibatch count; all algorithm settings are equal."""
    (small,) = load_experiments(str(ROOT / "tuned_examples" / "mappg_walker.yaml")).values()
    (big,) = load_experiments(str(ROOT / "tuned_examples" / "cluster" / "mappg_walker_32cpu.yaml")).values()
    a, b = small["config"], big["config"]
    n = b["num_learners"]
    assert n >= 2 and a.get("num_learners", 0) <= 1
    assert b["train_batch_size_per_learner"] * n == a["train_batch_size_per_learner"]
    assert (a["train_batch_size_per_learner"] // a["minibatch_size"]
            == b["train_batch_size_per_learner"] // b["minibatch_size"])
    scaling = {"num_learners", "num_cpus_per_learner", "num_env_runners",
               "num_cpus_per_env_runner", "num_envs_per_env_runner",
               "train_batch_size_per_learner", "minibatch_size"}
    assert {k: v for k, v in a.items() if k not in scaling} == {
        k: v for k, v in b.items() if k not in scaling}
    assert small["stop"] == big["stop"] and small["env"] == big["env"]
    cpus = b["num_env_runners"] * b["num_cpus_per_env_runner"] + n * b["num_cpus_per_learner"] + 1
    assert cpus <= 32


def run_readme_python(tmp_path, marker, old_path, new_path):
    """Runs README's python block containing ``marker`` with ``old_path`` redirected."""
    import subprocess
    import sys

    code = [c for c in re.findall(r"```python\n(.*?)```", README, flags=re.S) if marker in c][0]
    proc = subprocess.run([sys.executable, "-c", code.replace(old_path, str(new_path))],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_readme_python_example_runs(tmp_path):
    run_readme_python(tmp_path, "save_to_path", "/tmp/mappg_ckpt", tmp_path / "ckpt")
    assert (tmp_path / "ckpt").is_dir()


def test_readme_tune_example_runs(tmp_path):
    run_readme_python(tmp_path, "tune.Tuner", "/tmp/mappg_tune", tmp_path / "tune")
    assert len([p for p in (tmp_path / "tune").glob("*/*") if p.is_dir()]) == 4
