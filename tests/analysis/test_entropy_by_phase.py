"""analysis/entropy_by_phase.py: entropy changes across aux phases against the other iterations."""

import csv

import pytest

from tests.analysis import analysis_script

by_phase = analysis_script("entropy_by_phase")


def progress(folder, entropies, aux=None):
    """A trial's progress.csv: one actor's entropy per iteration, and the aux flag."""
    folder.mkdir(parents=True)
    cols = ["learners/agent_0/entropy"] + (["mappg/aux_phase_ran"] if aux is not None else [])
    with open(folder / "progress.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i, e in enumerate(entropies):
            w.writerow([e] + ([float(aux[i])] if aux is not None else []))
    return folder


def test_changes_split_at_the_aux_phases(tmp_path):
    # aux at iterations 1 and 3: changes 1->2 (+1.0) and 3->4 (+1.0) span one; 0->1, 2->3: -0.5
    d = progress(tmp_path / "t", [2.0, 1.5, 2.5, 2.0, 3.0], aux=[0, 1, 0, 1, 0])
    across, other = by_phase.steps(d / "progress.csv")[0]["agent_0"]
    assert across == pytest.approx([1.0, 1.0]) and other == pytest.approx([-0.5, -0.5])


def test_report_lines(tmp_path, capsys):
    progress(tmp_path / "mappg", [0.0, 0.1, 0.3, 0.5, 0.8, 0.8, 1.0], aux=[0, 1, 0, 1, 0, 1, 0])
    progress(tmp_path / "mappo", [1.0, 1.5, 2.0], aux=[0, 0, 0])
    assert by_phase.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # mappg: across 0.2, 0.3, 0.2 (mean 0.23333), other 0.1, 0.2, 0.0
    assert "mappg agent_0: across an aux phase n=3 mean +0.23333 sum +0.700; other n=3 mean +0.10000" in out
    assert "Welch p = " in out
    assert "mappo agent_0: no aux phase; change per iteration n=2 mean +0.50000 sum +1.000" in out


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "missing", "no such folder"),
    (lambda p: p, "no progress.csv under it"),
])
def test_wrong_input_says_what_to_change(tmp_path, make, message):
    with pytest.raises(SystemExit, match=message):
        by_phase.main([str(make(tmp_path))])
