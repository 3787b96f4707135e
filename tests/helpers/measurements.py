"""A made-up measuring environment, as `experiments.inference_benchmark.environment` records it, and the check of a
measuring script's usage errors, for the tests of the pages written from result files."""

from collections.abc import Callable
from pathlib import Path

import pytest


def made_up_environment(command: str) -> dict:
    """An environment of `command` on "Some CPU" (2 cores, avx512_bf16 but no AMX) on 2026-01-02 03:04 UTC."""
    return {
        "command": command,
        "date": "2026-01-02 03:04 UTC",
        "cpu": "Some CPU",
        "cpu_flags": ["avx512_bf16"],
        "cpu_count": 2,
        "torch": "2.0",
        "lerobot": "0.6.1",
    }


def page_without_section(directory: Path) -> Path:
    """A docs page in `directory` that holds no measured section."""
    page = directory / "page.md"
    page.write_text("# No markers\n")
    return page


def assert_usage_errors(main: Callable[[list[str]], None], cases: list[tuple[list[str], str]], capsys) -> None:
    """Each (argv, message) of `cases` makes the script's `main` exit with a usage error (code 2) that says
    `message`."""
    for argv, message in cases:
        with pytest.raises(SystemExit) as stop:
            main(argv)
        assert stop.value.code == 2 and message in capsys.readouterr().err, (argv, message)
