import json

from rllib_mappg.experiments.runner import earlier_seeds_note


def _trial(cell, name, seed):
    (cell / name).mkdir(parents=True)
    (cell / name / "params.json").write_text(json.dumps({"seed": seed}))


def test_a_cell_folder_with_other_seeds_says_they_resume_first(tmp_path):
    cell = tmp_path / "table1" / "reference" / "MAPPO"
    assert earlier_seeds_note(cell, [2]) is None  # no folder yet
    _trial(cell, "MAPPG_mpe_0_seed=0", 0)
    _trial(cell, "MAPPG_mpe_1_seed=1", 1)
    note = earlier_seeds_note(cell, [2])
    assert f"{cell} also holds seeds 0, 1 of an earlier run" in note
    assert "resumes first" in note and "--storage-path" in note
    # Only the seeds asked for, or more seeds over the same ones: nothing to say.
    assert earlier_seeds_note(cell, [0, 1]) is None
    assert earlier_seeds_note(cell, [0, 1, 2]) is None
    assert "holds seed 1 of" in earlier_seeds_note(cell, [0])
