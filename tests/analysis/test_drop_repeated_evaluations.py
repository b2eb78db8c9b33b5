"""analysis/drop_repeated_evaluations.py: an evaluation logged twice is kept once."""

from tests.analysis import analysis_script

dre = analysis_script("drop_repeated_evaluations")


def test_the_copy_one_iteration_later_is_dropped_per_seed(tmp_path, capsys):
    path = tmp_path / "table1_eval_histories.csv"
    path.write_text("task,algo,seed,env_steps,value\n"
                    "reference,MAPPG,0,32000,-26.5\n"
                    "reference,MAPPG,0,35200,-26.5\n"
                    "reference,MAPPG,1,32000,-26.5\n"   # another seed: not a copy
                    "reference,MAPPG,0,64000,-20.25\n"
                    "reference,MAPPG,0,67200,-20.25\n"
                    "reference,MAPPG,0,96000,-26.5\n")  # an earlier value again: kept
    assert dre.main([str(path)]) == 0
    assert path.read_text().splitlines()[1:] == [
        "reference,MAPPG,0,32000,-26.5", "reference,MAPPG,1,32000,-26.5",
        "reference,MAPPG,0,64000,-20.25", "reference,MAPPG,0,96000,-26.5"]
    assert "2 of 6 points were repeats" in capsys.readouterr().out


def test_a_file_without_seed_and_value_columns_is_refused(tmp_path, capsys):
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    assert dre.main([str(path)]) == 2
    assert "not a report's histories CSV" in capsys.readouterr().err
    assert path.read_text() == "a,b\n1,2\n"
