"""Measured sections of the docs pages, written from a result file by the command that measured it.

A section is the text between the two HTML comments `<!-- NAME: begin ... -->` and `<!-- NAME: end -->` of a page:
the command replaces that text and nothing else, so the hand-written explanation around it stays. Each section
opens with what measured it (`measurement_paragraph`): the command, the date, the CPU and its bfloat16 flags, the
load. A script takes `--page` and `--from-results` (`parse_arguments`): the latter writes the section from an
earlier run's result file without measuring again (`section_from_results`).
"""

import argparse
import json
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

from experiments.commands import check_output_files
from experiments.inference_benchmark import BFLOAT16_FLAGS, environment

Render = Callable[[dict, Path, dict, bool], str]


def section_markers(name: str, command: str) -> tuple[str, str]:
    """The begin and end comments of the section `name`, which `command` writes."""
    return f"<!-- {name}: begin (written by {command}; do not edit by hand) -->", f"<!-- {name}: end -->"


def replace_section(text: str, name: str, content: str) -> str:
    """`text` with the lines between the section `name`'s markers replaced by `content`.

    Args:
        text: The page.
        name: The section's name, as its markers spell it.
        content: The section's new text, without the markers.

    Raises:
        ValueError: The page lacks either marker, holds one twice, or ends the section before it begins.
    """
    begins = list(re.finditer(rf"^<!-- {re.escape(name)}: begin\b.*-->$", text, flags=re.MULTILINE))
    ends = list(re.finditer(rf"^<!-- {re.escape(name)}: end -->$", text, flags=re.MULTILINE))
    if len(begins) != 1 or len(ends) != 1 or ends[0].start() < begins[0].end():
        raise ValueError(
            f"The page must hold the section {name!r} once, between a line `<!-- {name}: begin ... -->` and a later "
            f"line `<!-- {name}: end -->`. Found {len(begins)} begin and {len(ends)} end markers."
        )
    return text[: begins[0].end()] + "\n" + content.strip("\n") + "\n" + text[ends[0].start() :]


def check_section(page: Path, name: str) -> None:
    """Raise ValueError unless `page` exists and holds the section `name` (`replace_section`), before any work."""
    if not page.is_file():
        raise ValueError(f"{page} is not a file: the section {name!r} is written into an existing page.")
    replace_section(page.read_text(), name, "")


def write_section(page: Path, name: str, content: str) -> None:
    """Replace the section `name` of `page` with `content` (`replace_section`)."""
    page.write_text(replace_section(page.read_text(), name, content))


def machine_description(environment: dict) -> str:
    """The CPU of `inference_benchmark.environment`: its model, core count and bfloat16 flags, and the versions."""
    flags = ", ".join(f"{flag}: {'yes' if flag in environment['cpu_flags'] else 'no'}" for flag in BFLOAT16_FLAGS)
    return (
        f"{environment['cpu']}, {environment['cpu_count']} cores shared with any other work, {flags}; torch "
        f"{environment['torch']}, LeRobot {environment['lerobot']}"
    )


def measurement_paragraph(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """What a section says of the measurement it shows.

    Args:
        results: The result file's contents; its "environment" (`inference_benchmark.environment` of the measuring
            command) and "uptime" ([when, `uptime`] pairs), where it has them.
        result_file: The result file the section is written from.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file rather than by the measurement.

    Returns:
        A Markdown paragraph: the command, date, CPU and load of the measurement and its result file, and, when
        written from an existing file, that file's date and the command that wrote the section.
    """
    measured = results.get("environment")
    if measured is None or from_results:
        file_date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(result_file.stat().st_mtime))
    if measured is None:
        sentences = [
            (
                f"From `{result_file}` ({file_date}), a result file that records neither the command, the date, the "
                "CPU nor the load of its measurement (it predates their recording). The CPU of the machine that "
                f"wrote this section: {machine_description(writer)}."
            )
        ]
    else:
        sentences = [
            (
                f"Measured by `{measured['command']}` on {measured['date']} ({machine_description(measured)}); "
                f"result file `{result_file}`" + (f" ({file_date})." if from_results else ".")
            )
        ]
    loads = results.get("uptime")
    if loads:
        sentences.append("Load (`uptime`): " + "; ".join(f"{when}: `{load}`" for when, load in loads) + ".")
    if from_results:
        sentences.append(f"Section written by `{writer['command']}` on {writer['date']}.")
    return " ".join(sentences)


def add_page_arguments(parser: argparse.ArgumentParser) -> None:
    """`--page`, the docs page whose section the results replace, and `--from-results`, an earlier run's result
    file to write it from instead of measuring."""
    parser.add_argument("--page", type=Path, help="the docs page whose measured section the results replace")
    parser.add_argument(
        "--from-results", type=Path, help="write --page from this results.json of an earlier run; run nothing"
    )


def check_page_arguments(
    parser: argparse.ArgumentParser, args: argparse.Namespace, section: str, required: dict[str, object]
) -> None:
    """Exit with a usage error, before any work, unless the `required` arguments ({flag: value}) are given or
    `--from-results` names a file and comes with `--page`, and unless a `--page` holds `section`."""
    if args.from_results is None and any(value is None for value in required.values()):
        parser.error(f"{' and '.join(required)} are required, unless --from-results writes --page from a file.")
    if args.from_results is not None and args.page is None:
        parser.error("--from-results writes a page: pass --page too.")
    if args.from_results is not None and not args.from_results.is_file():
        parser.error(f"--from-results {args.from_results} is not a file.")
    if args.page is not None:
        check_output_files(parser, {"--page": args.page})
        try:
            check_section(args.page, section)
        except ValueError as error:
            parser.error(f"--page: {error}")


def parse_arguments(
    parser: argparse.ArgumentParser,
    argv: list[str] | None,
    section: str,
    required: tuple[str, ...],
    render: Callable[[dict, Path, dict, bool], str],
    script: str,
) -> argparse.Namespace | None:
    """A measuring script's arguments with `--page` and `--from-results` (`add_page_arguments`), checked before any
    work (`check_page_arguments`: the flags `required` unless `--from-results`, a page that holds `section`).

    Returns:
        None where `--from-results` asked for the page's section only: it is written then (`section_from_results`
        with `render`, as `script` with `argv`); the arguments otherwise.
    """
    add_page_arguments(parser)
    args = parser.parse_args(argv)
    values = {flag: getattr(args, flag.removeprefix("--").replace("-", "_")) for flag in required}
    check_page_arguments(parser, args, section, values)
    if args.from_results is None:
        return args
    section_from_results(args.from_results, args.page, section, render, script, argv)
    return None


def command_line(script: str, argv: list[str] | None) -> list[str]:
    """The command line this process runs as, for the page: `sys.argv`, or `script` and `argv` given to `main`."""
    return sys.argv if argv is None else [script, *argv]


def section_from_results(
    result_file: Path,
    page: Path,
    section: str,
    render: Render,
    script: str,
    argv: list[str] | None,
) -> None:
    """Replace the `section` of `page` by `render(results, result_file, writer, True)` of an earlier run's
    `result_file`, `writer` being the environment of this command (`script` with `argv`)."""
    results = json.loads(result_file.read_text())
    write_section(page, section, render(results, result_file, environment(command_line(script, argv)), True))
    print(f"Wrote the section {section} of {page} from {result_file}")


def write_results(
    results: dict,
    result_file: Path,
    page: Path | None,
    section: str,
    render: Render,
    script: str,
    argv: list[str] | None,
) -> str:
    """After a measurement: record the measuring command's environment (`script` with `argv`) in `results`, write
    them to `result_file`, print `render(results, result_file, environment, False)` and with `page` replace its
    `section` by it.

    Returns:
        The rendered section.
    """
    results["environment"] = environment(command_line(script, argv))
    result_file.parent.mkdir(parents=True, exist_ok=True)
    result_file.write_text(json.dumps(results, indent=1))
    content = render(results, result_file, results["environment"], False)
    print(content)
    print(f"Wrote {result_file}")
    if page is not None:
        write_section(page, section, content)
        print(f"Wrote the section {section} of {page}")
    return content
