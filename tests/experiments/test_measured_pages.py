"""The measured sections of the docs pages (`experiments.pages`) and the rollout pages' writers, on made-up results
(the rollouts themselves take minutes)."""

import json
import os

import pytest
from helpers.measurements import assert_usage_errors, made_up_environment, page_without_section

from experiments import async_inference, continuation, rollout_rtc
from experiments.pages import check_section, replace_section, section_markers, write_section
from experiments.rollout_rtc import rollout_section

PAGE = """# A page

Hand-written text before.

{first_begin}
old numbers
{first_end}

Text between.

{other_begin}
the other section
{other_end}

Hand-written text after.
"""


def page_text() -> str:
    first, other = section_markers("first", "scripts/first.py --page"), section_markers("other", "x")
    return PAGE.format(first_begin=first[0], first_end=first[1], other_begin=other[0], other_end=other[1])


def test_replace_section_replaces_only_its_section():
    text = replace_section(page_text(), "first", "new table\n")
    assert "old numbers" not in text and "new table" in text
    begin, end = section_markers("first", "scripts/first.py --page")
    assert f"{begin}\nnew table\n{end}\n" in text
    for kept in ("Hand-written text before.", "Text between.", "the other section", "Hand-written text after."):
        assert kept in text
    assert replace_section(text, "first", "old numbers") == page_text(), "replacing back restores the page"


@pytest.mark.parametrize(
    "text",
    [
        "# A page without markers\n",
        "<!-- first: begin (written by x) -->\nno end\n",
        "no begin\n<!-- first: end -->\n",
        "<!-- first: end -->\nreversed\n<!-- first: begin (written by x) -->\n",
        "<!-- first: begin (x) -->\n<!-- first: end -->\n<!-- first: begin (x) -->\n<!-- first: end -->\n",
    ],
)
def test_replace_section_fails_clearly_without_exactly_one_pair_of_markers(text):
    with pytest.raises(ValueError, match="must hold the section 'first' once.*<!-- first: end -->"):
        replace_section(text, "first", "new")


def test_check_section_names_a_missing_page_and_a_page_without_the_section(tmp_path):
    with pytest.raises(ValueError, match="is not a file"):
        check_section(tmp_path / "missing.md", "first")
    page = tmp_path / "page.md"
    page.write_text(page_text())
    check_section(page, "first")
    with pytest.raises(ValueError, match="'third'"):
        check_section(page, "third")
    write_section(page, "other", "replaced")
    assert "replaced" in page.read_text() and "old numbers" in page.read_text()


ENVIRONMENT = made_up_environment(
    "OMP_NUM_THREADS=1 python scripts/rollout_rtc.py --checkpoint CKPT --output-dir OUT --page P"
)


def made_up_results(with_environment: bool = True, client: bool = False) -> dict:
    row = {
        "mode": "rtc",
        "inference_steps": 2,
        "episodes": 7,
        "success": 0.857,
        "dtwd": 0.9123,
        "jerk_ratio": 1.234,
        "frames_per_episode": 247.5,
        "delays": {"0": 7, "3": 140},
        "dropped": {"3": 140},
        "chunks_per_frame": 0.33,
    }
    results = {
        "settings": {"checkpoint": "/ckpt", "shape": "Sshape", "variant": "sphere", "queue_threshold": 8},
        "rows": [row, {**row, "mode": "sync", "inference_steps": 0, "delays": {}, "chunks_per_frame": None}],
        "runs": [{"wall_s": 30.4}, {"wall_s": 40.2}],
        "uptime": [["before", "load average: 1.00"], ["after", "load average: 2.00"]],
    }
    if client:
        results["client"] = {"aggregate_fn_name": "weighted_average", "inference_latency": 1 / 30}
    if with_environment:
        results["environment"] = ENVIRONMENT
    return results


def test_the_section_names_the_command_date_cpu_load_settings_and_table(tmp_path):
    result_file = tmp_path / "results.json"
    result_file.write_text("{}")
    section = rollout_section(made_up_results(), result_file, ENVIRONMENT, from_results=False)
    assert f"Measured by `{ENVIRONMENT['command']}` on 2026-01-02 03:04 UTC (Some CPU, 2 cores" in section
    assert "avx512_bf16: yes, amx_bf16: no" in section and f"result file `{result_file}`." in section
    assert "before: `load average: 1.00`; after: `load average: 2.00`" in section
    assert "`variant` sphere, `queue_threshold` 8" in section and "2 runs, 71 s of wall time in all" in section
    assert "| rtc | 2 | 7 | 86% | 0.91 |" in section and "0: 7, 3: 140 |" in section
    assert "| sync | 0 | 7 |" in section
    assert "Section written by" not in section and "client" not in section


def test_a_section_from_an_old_result_file_names_the_file_its_date_and_the_writer(tmp_path):
    result_file = tmp_path / "results.json"
    result_file.write_text("{}")
    os.utime(result_file, (1_800_000_000, 1_800_000_000))
    writer = {**ENVIRONMENT, "command": "python scripts/async_inference.py --from-results F", "cpu": "Other CPU"}
    old = made_up_results(with_environment=False, client=True)
    del old["uptime"]
    section = rollout_section(old, result_file, writer, from_results=True)
    assert f"From `{result_file}` (2027-01-15 08:00 UTC), a result file that records neither" in section
    assert "The CPU of the machine that wrote this section: Other CPU" in section and "Load" not in section
    assert "Section written by `python scripts/async_inference.py --from-results F` on 2026-01-02" in section
    assert "The robot client and server: `aggregate_fn_name` weighted_average, `inference_latency` 0.03333" in section


@pytest.mark.parametrize(
    "module, section",
    [(rollout_rtc, "rollout-rtc-results"), (async_inference, "async-inference-results")],
)
def test_each_script_writes_its_section_from_a_result_file_without_running(module, section, tmp_path):
    assert module.PAGE_SECTION == section
    result_file = tmp_path / "results.json"
    result_file.write_text(json.dumps(made_up_results(client=module is async_inference)))
    page = tmp_path / "page.md"
    begin, end = section_markers(section, "x")
    page.write_text(f"Before.\n{begin}\nold numbers\n{end}\nAfter.\n")
    module.main(["--from-results", str(result_file), "--page", str(page)])
    text = page.read_text()
    assert "old numbers" not in text and text.startswith(f"Before.\n{begin}\nMeasured by `{ENVIRONMENT['command']}`")
    assert text.endswith(f"| sync | 0 | 7 | 86% | 0.91 | - | 1.23 | - | - | - | - | 248 | - | - |\n{end}\nAfter.\n")
    assert f"Section written by `OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '')} python " in text
    assert "--from-results" in text.split("Section written by")[1]


@pytest.mark.parametrize("module", [rollout_rtc, async_inference])
def test_the_arguments_are_refused_before_any_run(module, tmp_path, capsys):
    page = page_without_section(tmp_path)
    cases = [
        (["--checkpoint", "CKPT", "--output-dir", str(tmp_path), "--page", str(page)], "--page: The page must hold"),
        (["--output-dir", str(tmp_path)], "--checkpoint and --output-dir are required"),
        (["--from-results", str(page)], "--from-results writes a page: pass --page too"),
        (["--from-results", str(tmp_path / "none.json"), "--page", str(page)], "is not a file"),
    ]
    assert_usage_errors(module.main, cases, capsys)
    assert not (tmp_path / "runs").exists()


def test_after_the_runs_the_results_and_the_section_are_written_with_the_measuring_command(tmp_path):
    page = tmp_path / "page.md"
    begin, end = section_markers("rollout-rtc-results", "x")
    page.write_text(f"{begin}\nold numbers\n{end}\n")
    results = made_up_results(with_environment=False)
    argv = ["--checkpoint", "CKPT", "--output-dir", str(tmp_path), "--page", str(page)]
    rollout_rtc.save_results(results, tmp_path, "scripts/rollout_rtc.py", argv, page, "rollout-rtc-results")
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["environment"]["command"].endswith("python scripts/rollout_rtc.py " + " ".join(argv))
    assert (tmp_path / "results.md").read_text() == rollout_rtc.table(saved["rows"]) + "\n"
    text = page.read_text()
    assert f"Measured by `{saved['environment']['command']}` on {saved['environment']['date']}" in text
    assert f"result file `{tmp_path / 'results.json'}`." in text and "Section written by" not in text
    assert "old numbers" not in text and "| rtc | 2 | 7 |" in text


def made_up_continuation_results() -> dict:
    row = {
        "run": "S S^2",
        "temperature": 0.25,
        "variant": continuation.DEFAULT,
        "pc_success": 100.0,
        "dtwd_mean": 0.6612,
        "jerk_ratio_mean": 0.84,
        "jerk_ratio_max": 2.5,
        "ldlj_mean": -12.3,
        "largest_norm_deviation": 1.2e-7,
        "select_action_ms_mean": 2.5,
        "wall_s": 40.0,
    }
    before = {**row, "variant": continuation.BEFORE, "jerk_ratio_mean": 812.0, "wall_s": 20.0}
    return {
        "settings": {"runs": {"S S^2": ["/ckpt", "Sshape", "sphere"]}, "temperatures": [0.25], "draws": 3},
        "variants": {name: continuation.VARIANTS[name] for name in (continuation.BEFORE, continuation.DEFAULT)},
        "rows": [before, row],
        "replan_ms": {"S S^2": {"plain_ms": 1.5, "continued_ms": 2.75}},
        "uptime": [["before", "load average: 1.00"], ["after", "load average: 2.00"]],
        "environment": ENVIRONMENT,
    }


def test_the_continuation_comparison_writes_its_section_from_a_result_file(tmp_path):
    result_file = tmp_path / "results.json"
    result_file.write_text(json.dumps(made_up_continuation_results()))
    page = tmp_path / "page.md"
    begin, end = section_markers(continuation.PAGE_SECTION, "x")
    page.write_text(f"Before.\n{begin}\nold numbers\n{end}\nAfter.\n")
    continuation.main(["--from-results", str(result_file), "--page", str(page)])
    text = page.read_text()
    assert "old numbers" not in text and text.startswith(f"Before.\n{begin}\nMeasured by `{ENVIRONMENT['command']}`")
    assert "Runs: S S^2: `/ckpt`, Sshape on sphere. From each demonstration start, 3 rollouts" in text
    assert "(0.25) and option; 60 s of rollouts in all" in text
    # As sampled names the settings it changes; the default changes none.
    assert "- as sampled (no continuation): `n_action_steps=4`, `continuation_schedule=zeros`, `smoothing_" in text
    assert f"- {continuation.DEFAULT}: the policy defaults, `n_action_steps=1`, " in text
    assert f"| S S^2 | 0.25 | {continuation.DEFAULT} | 100 | 0.66 | 0.8, 2.5 | -12.30 | 1.2e-07 | 2.50 |" in text
    assert text.endswith(f"- S S^2: 1.50 ms as sampled, 2.75 ms continued\n{end}\nAfter.\n")
    assert "--from-results" in text.split("Section written by")[1]


def test_the_continuation_comparison_refuses_its_arguments_before_any_run(tmp_path, capsys):
    page = tmp_path / "page.md"
    page.write_text("# No markers\n")
    for argv, message in [
        (
            ["--run", f"S={tmp_path}:Sshape:sphere", "--output", str(tmp_path / "r.json"), "--page", str(page)],
            "--page: The page must hold",
        ),
        (["--output", str(tmp_path / "r.json")], "--run and --output are required"),
        (["--from-results", str(page)], "--from-results writes a page: pass --page too"),
    ]:
        with pytest.raises(SystemExit):
            continuation.main(argv)
        assert message in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
