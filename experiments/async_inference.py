"""RFMP through LeRobot's asynchronous inference on the simulated LASA robot, against `lerobot-rollout`'s
synchronous engine on the same checkpoint and starts (`scripts/async_inference.py`).

One `lerobot-rfmp-policy-server` on 127.0.0.1 serves every run; each run is LeRobot's unchanged robot client
(through `logged_client`, which keeps the robot's motion) on `--robot.type=lasa_sim` from one start, for
`episode_length` executed actions. The synchronous runs are `rollout_rtc`'s "sync" mode (`lerobot-rollout
--inference.type=sync`, recorded and read back). Both are measured alike (`rollout_rtc.measure_episode`): success is
the LASA environment's test at the position the last action moves to.
"""

import json
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from experiments.commands import run_command
from experiments.inference_benchmark import uptime
from experiments.pages import parse_arguments
from experiments.rollout_rtc import (
    RolloutSettings,
    measure_episode,
    robot_arguments,
    rollout_parser,
    rollout_section,
    run_one,
    save_results,
    summarize,
)
from lerobot_rfmp.lasa import load_demonstrations
from lerobot_rfmp.robots import lasa_environment

SERVER_STARTED = "PolicyServer started"
# The server's line for every chunk it computed, with the step of the observation.
CHUNK_LINE = re.compile(r"Action chunk #(\d+) generated")
PAGE_SECTION = "async-inference-results"  # the section of docs/async-inference.md that `--page` writes


@dataclass
class ClientSettings:
    """LeRobot's robot client and policy server settings of every asynchronous run.

    Args:
        actions_per_chunk: `--actions_per_chunk`, the chunk's actions the server sends. None: the checkpoint's
            horizon.
        chunk_size_threshold: `--chunk_size_threshold`: the client sends observations once its queue holds at most
            this fraction of a chunk (LeRobot's default 0.5).
        aggregate_fn_name: `--aggregate_fn_name`: how the client merges a new chunk's actions with the queued ones
            of the same steps (LeRobot's default "weighted_average").
        inference_latency: The server's `--inference_latency`: the least time it takes per chunk, in seconds
            (LeRobot's default 1/30).
        timeout_s: A client run ends after this long, however few actions it executed.
    """

    actions_per_chunk: int | None = None
    chunk_size_threshold: float = 0.5
    aggregate_fn_name: str = "weighted_average"
    inference_latency: float = 1 / 30
    timeout_s: int = 300


def free_port() -> int:
    """A TCP port of 127.0.0.1 free now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for(log: Path, pattern: str, process: subprocess.Popen, timeout: float) -> re.Match:
    """The first match of `pattern` in the growing `log` of `process`; AssertionError with the log if the process
    ends or `timeout` seconds pass first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        match = re.search(pattern, log.read_text(errors="replace"))
        if match:
            return match
        assert process.poll() is None, f"{process.args} exited ({process.returncode}):\n{log.read_text()[-5000:]}"
        time.sleep(0.5)
    raise AssertionError(f"No {pattern!r} in {log} after {timeout} s:\n{log.read_text()[-5000:]}")


@contextmanager
def policy_server(log: Path, port: int, fps: int, inference_latency: float, cwd: Path) -> Iterator[Path]:
    """`lerobot-rfmp-policy-server` on 127.0.0.1, started and listening within the block, and stopped after it.

    Args:
        log: The server's output.
        port: The server's port.
        fps: The server's `--fps`, the control rate.
        inference_latency: The server's `--inference_latency`: the least time it takes per chunk, in seconds.
        cwd: The server's working directory, where LeRobot writes its log files (`cwd`/logs).

    Yields:
        `log`.
    """
    command = [
        str(Path(sys.executable).parent / "lerobot-rfmp-policy-server"),
        "--host=127.0.0.1",
        f"--port={port}",
        f"--fps={fps}",
        f"--inference_latency={inference_latency}",
    ]
    with log.open("w") as out:
        server = subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, cwd=cwd, env=os.environ | {"PYTHONUNBUFFERED": "1"}
        )
    try:
        wait_for(log, SERVER_STARTED, server, timeout=300)
        yield log
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def client_arguments(
    settings: RolloutSettings, client: ClientSettings, seed: int, port: int, calibration_dir: Path
) -> list[str]:
    """The arguments of LeRobot's robot client (`python -m lerobot.async_inference.robot_client`) for RFMP on
    `lasa_sim` from the start of `seed`, at the demonstrations' fps."""
    demos = load_demonstrations(settings.shape, settings.variant)
    return [
        f"--server_address=127.0.0.1:{port}",
        *robot_arguments(settings, seed, calibration_dir),
        "--policy_type=rfmp",
        f"--pretrained_name_or_path={settings.checkpoint}",
        f"--actions_per_chunk={client.actions_per_chunk or settings.horizon}",
        f"--chunk_size_threshold={client.chunk_size_threshold}",
        f"--aggregate_fn_name={client.aggregate_fn_name}",
        f"--fps={demos.fps}",
        f"--task={demos.task}",
    ]


def run_async(
    settings: RolloutSettings, client: ClientSettings, seed: int, port: int, server_log: Path, output_dir: Path
) -> dict:
    """One robot client run against the running server (cached in `output_dir/runs/`), in `rollout_rtc`'s run
    format: "chunks" is the chunks the server computed during it."""
    name = f"async_seed{seed}"
    result_file = output_dir / "runs" / f"{name}.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    logs = output_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    trace_file = logs / f"{name}.trace.json"
    chunks_before = len(CHUNK_LINE.findall(server_log.read_text()))
    arguments = client_arguments(settings, client, seed, port, output_dir / "calibration")
    command = [sys.executable, "-m", "experiments.logged_client", str(trace_file)]
    command += [str(settings.episode_length), str(client.timeout_s), *arguments]
    wall_s = run_command(command, logs / f"{name}.log", cwd=output_dir)
    time.sleep(1.0)  # the server logs the chunk the client asked for last
    trace = json.loads(trace_file.read_text())
    if not trace["actions"]:
        sys.exit(f"The robot client of seed {seed} executed no action in {client.timeout_s} s: see {logs}.")
    start = _start_position(settings, seed)
    positions, actions = np.asarray(trace["positions"]), np.asarray(trace["actions"])
    states = np.concatenate([start[None], positions[:-1]])
    result = {
        "mode": "async",
        "inference_steps": 0,
        "seed": seed,
        "wall_s": wall_s,
        "timed_out": trace["timed_out"],
        "chunks": len(CHUNK_LINE.findall(server_log.read_text())) - chunks_before,
        "dropped": {},
        "delays": {},
        "episodes": [measure_episode(settings, seed, states, actions)],
    }
    result_file.parent.mkdir(parents=True, exist_ok=True)
    result_file.write_text(json.dumps(result, indent=1))
    return result


def _start_position(settings: RolloutSettings, seed: int) -> np.ndarray:
    """Where `lasa_sim` starts for `seed`: its environment's reset."""
    observation, _ = lasa_environment(settings.robot(seed)).reset(seed=seed)
    return np.asarray(observation["agent_pos"], dtype=np.float64)


def main(argv: list[str] | None = None) -> None:
    parser = rollout_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--actions-per-chunk", type=int, help="default: the checkpoint's horizon")
    parser.add_argument("--chunk-size-threshold", type=float, default=0.5)
    parser.add_argument("--aggregate-fn-name", default="weighted_average")
    parser.add_argument("--inference-latency", type=float, default=1 / 30, help="the server's, in seconds")
    required = ("--checkpoint", "--output-dir")
    args = parse_arguments(parser, argv, PAGE_SECTION, required, rollout_section, "scripts/async_inference.py")
    if args is None:
        return
    settings = RolloutSettings(
        checkpoint=args.checkpoint.absolute(),  # the clients run in the output directory
        shape=args.shape,
        variant=args.variant,
        start=args.start,
        episode_length=args.episode_length,
    )
    client = ClientSettings(
        args.actions_per_chunk, args.chunk_size_threshold, args.aggregate_fn_name, args.inference_latency
    )
    output_dir = args.output_dir.absolute()
    (output_dir / "logs").mkdir(parents=True, exist_ok=True)
    loads = [("before", uptime())]
    runs = [run_one(settings, "sync", 0, seed, output_dir) for seed in args.seeds]
    port, fps = free_port(), load_demonstrations(settings.shape, settings.variant).fps
    with policy_server(output_dir / "logs" / "server.log", port, fps, client.inference_latency, output_dir) as log:
        runs += [run_async(settings, client, seed, port, log, output_dir) for seed in args.seeds]
    loads.append(("after", uptime()))
    results = {
        "settings": {**asdict(settings), "checkpoint": str(settings.checkpoint)},
        "client": asdict(client),
        "rows": summarize(runs),
        "runs": runs,
        "uptime": loads,
    }
    save_results(results, output_dir, "scripts/async_inference.py", argv, args.page, PAGE_SECTION)
