"""The wheel built from the repository, installed in a fresh virtual environment, converts, trains and evaluates from
a directory outside the repository: the plugin ships everything it needs (no `configs/`, no `experiments`)."""

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.commands import ENV, run

REPOSITORY = Path(__file__).parents[1]
UV = os.environ.get("UV") or shutil.which("uv")  # `uv run` (what `make test` runs) names its own binary


@pytest.mark.slow
@pytest.mark.skipif(UV is None, reason="uv builds the wheel and the environment (`make setup` installs it)")
def test_wheel_trains_and_evaluates_outside_the_repository(tmp_path):
    subprocess.run([UV, "build", "--wheel", "--out-dir", tmp_path / "dist"], cwd=REPOSITORY, check=True, env=ENV)
    (wheel,) = (tmp_path / "dist").glob("lerobot_policy_rfmp-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([UV, "venv", "--python", sys.executable, venv], check=True, env=ENV)
    python = venv / "bin" / "python"
    # The dependencies are this environment's (a directory on the path, whose .pth files are not read: the
    # development install's path to the repository stays out); the plugin is the wheel alone.
    fresh_site = Path(run(python, "-c", "import site; print(site.getsitepackages()[0])").strip())
    (fresh_site / "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([UV, "pip", "install", "--python", python, "--no-deps", wheel], check=True, env=ENV)

    work = tmp_path / "work"
    work.mkdir()
    env = {key: value for key, value in ENV.items() if key != "PYTHONPATH"}
    where = run(python, "-c", "import lerobot_rfmp, experiments", cwd=work, env=env, fails=True)
    assert "No module named 'experiments'" in where
    location = run(python, "-c", "import lerobot_rfmp; print(lerobot_rfmp.__file__)", cwd=work, env=env)
    assert str(fresh_site) in location and str(REPOSITORY) not in location

    run(venv / "bin" / "lerobot-rfmp-convert-lasa", "--shape", "Sshape", "--variant", "sphere", "--root",
        work / "data", "--no-images", cwd=work, env=env)  # fmt: skip
    run(python, "-m", "lerobot.scripts.lerobot_train", "--policy.type=rfmp", "--dataset.repo_id=local/sshape",
        "--dataset.root=data", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.references_per_sample=8",
        "--steps=5", "--batch_size=2", "--save_freq=5", "--env_eval_freq=0", "--num_workers=0",
        "--wandb.enable=false", "--output_dir=train", cwd=work, env=env)  # fmt: skip
    run(python, "-m", "lerobot.scripts.lerobot_eval", "--policy.path=train/checkpoints/last/pretrained_model",
        "--env.type=lasa", "--env.task=Sshape", "--env.variant=sphere", "--env.episode_length=20",
        "--eval.n_episodes=1", "--eval.batch_size=1", "--eval.use_async_envs=false", "--output_dir=eval",
        cwd=work, env=env)  # fmt: skip
    assert (work / "eval" / "eval_info.json").is_file()
