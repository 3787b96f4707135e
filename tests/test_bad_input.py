"""Bad input through the command lines a user types: each refused with a message that names the setting and the
value, before any work is done. (The Python-level checks are next to the code they guard, in the other modules.)"""

import pytest
from commands import BIN, run


@pytest.mark.slow
@pytest.mark.parametrize(
    ("flag", "message"),
    [
        ("--policy.state_noise_std=nan", "`state_noise_std` must be a finite number. Got nan."),
    ],
)
def test_lerobot_train_shows_why_an_rfmp_setting_is_refused(flag, message, sshape_dataset, tmp_path):
    output = run(
        BIN / "lerobot-train",
        "--policy.type=rfmp",
        flag,
        "--dataset.repo_id=local/sshape_euclidean",
        f"--dataset.root={sshape_dataset('euclidean', images=False)}",
        "--policy.push_to_hub=false",
        f"--output_dir={tmp_path / 'train'}",
        fails=True,
    )
    assert f"Invalid RFMPConfig: {message}" in output
    assert not (tmp_path / "train").exists()


@pytest.mark.slow
def test_lerobot_eval_shows_why_an_environment_setting_is_refused(tmp_path):
    output = run(
        BIN / "lerobot-eval",
        "--policy.path=unused",
        "--env.type=lasa",
        "--env.start=random",
        "--env.start_noise=nan",
        f"--output_dir={tmp_path / 'eval'}",
        fails=True,
    )
    assert "Invalid LasaEnvConfig: `start_noise` must be a finite number. Got nan." in output
