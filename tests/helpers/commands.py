"""Running the installed command-line tools as a user would: in a subprocess, offline, one intra-op thread."""

import json
import os
import subprocess
import sys
from pathlib import Path

ENV = os.environ | {"HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
ENV["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{ENV.get('PATH', '')}"
BIN = Path(sys.executable).parent


def run(
    *command: str | Path,
    cwd: Path | None = None,
    timeout: float = 600,
    fails: bool = False,
    env: dict[str, str] | None = None,
) -> str:
    """Run `command` and return its stdout and stderr; assert that it succeeds (or, with `fails`, that it fails).

    `env` replaces the environment `ENV` (for a test that controls the Hub's variables itself).
    """
    command = [str(part) for part in command]
    result = subprocess.run(
        command, env=ENV if env is None else env, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )
    succeeded = result.returncode == 0
    assert succeeded != fails, (
        f"{' '.join(command)} {'succeeded' if succeeded else 'failed'} (exit {result.returncode}):\n"
        f"{result.stdout[-3000:]}\n{result.stderr[-5000:]}"
    )
    return result.stdout + result.stderr


def lasa_eval(
    checkpoint: Path, manifold: str, output_dir: Path, *flags: str, episodes: int, episode_length: int
) -> dict:
    """Run `lerobot-eval` of a checkpoint on the LASA environment of `manifold` (in one process, on the CPU, with
    further `flags`) and return its `eval_info.json`."""
    run(
        BIN / "lerobot-eval",
        f"--policy.path={checkpoint}",
        "--env.type=lasa",
        f"--env.manifold={manifold}",
        f"--env.episode_length={episode_length}",
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={episodes}",
        "--eval.use_async_envs=false",
        "--policy.device=cpu",
        f"--output_dir={output_dir}",
        *flags,
    )
    return json.loads((output_dir / "eval_info.json").read_text())
