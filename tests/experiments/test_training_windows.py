"""The training-window benchmark's report: its JSON and the docs page written from it."""

import json

from experiments.training_windows import TrainingRun, markdown_page, run_name, write_report


def test_the_page_lists_every_run_from_the_result_file(tmp_path):
    runs = [
        TrainingRun(True, 400, 3, 0, [0.01, 0.03, 0.02], [0.001, 0.001], 50.0, (1.0, 1.5)),
        TrainingRun(False, 200, 3, 2, [0.05, 0.04], [0.05, 0.06], 90.0, (1.5, 2.0)),
    ]
    report = write_report("Sshape", runs, {"pc_success": 100.0, "n_episodes": 7}, tmp_path / "result.json")
    assert json.loads((tmp_path / "result.json").read_text()) == json.loads(json.dumps(report))
    assert report["runs"][0]["median_update_s"] == 0.02 and report["runs"][1]["median_data_s"] == 0.055
    page = markdown_page(report, "python scripts/benchmark_training_windows.py")
    assert "| in memory | 0 | 400 | 0.0200 | 0.0010 | 50 | 1.0, 1.5 |" in page
    assert "| loader | 2 | 200 | 0.0450 | 0.0550 | 90 | 1.5, 2.0 |" in page
    assert "100 % success" in page and "`python scripts/benchmark_training_windows.py`" in page
    assert run_name(True, 0) != run_name(True, 2) != run_name(False, 2)
