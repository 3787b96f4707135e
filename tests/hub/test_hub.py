"""Publishing to and loading from the Hugging Face Hub, against the loopback `FakeHub` and a local HF cache.

The uploads go through the real `huggingface_hub` client and LeRobot's own push code; only the server is fake.
The slow test runs `lerobot-train --policy.repo_id=...` (the end-of-training push) and `lerobot-eval
--policy.path=...` (loading by repo id from the cache, offline) as subprocesses.
"""

import copy
import json
import os
from dataclasses import dataclass
from pathlib import Path

import huggingface_hub
import pytest
import torch
from helpers.commands import BIN, run
from helpers.fake_hub import FakeHub
from huggingface_hub import constants as hub_constants
from huggingface_hub.repocard import RepoCard
from safetensors.torch import load as safetensors_load
from safetensors.torch import load_file

from lerobot_rfmp.datasets import convert_lasa as convert_module
from lerobot_rfmp.hub import checks
from lerobot_rfmp.hub.eval_results import main as push_eval_results_main
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig

POLICY_REPO = "alice/rfmp_lasa_sshape"
SUBPROCESS_TIMEOUT_S = 300


@pytest.fixture
def no_token(monkeypatch, tmp_path):
    """No Hugging Face token anywhere: no environment variable, no token file."""
    for name in ("HF_TOKEN", "HUGGING_FACE_HUB_TOKEN", "HF_OIDC_RESOURCE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(hub_constants, "HF_TOKEN_PATH", str(tmp_path / "no_token"))
    monkeypatch.setattr(hub_constants, "HF_STORED_TOKENS_PATH", str(tmp_path / "no_stored_tokens"))


@pytest.fixture
def fake_hub(monkeypatch):
    """A FakeHub that the in-process `huggingface_hub` client talks to, online, with a dummy token."""
    with FakeHub() as server:
        monkeypatch.setattr(hub_constants, "ENDPOINT", server.url)
        monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", False)
        # `huggingface_hub.upload_file` is bound to a module-level HfApi created at import, with the endpoint of then.
        monkeypatch.setattr(huggingface_hub.hf_api.api, "endpoint", server.url)
        monkeypatch.setenv("HF_TOKEN", "hf_dummy_token_for_the_fake_hub")

        # `RepoCard.validate` (called by `card.push_to_hub`) posts to a hard-coded https://huggingface.co URL;
        # send it to the configured endpoint instead.
        def validate(card, repo_type=None):
            huggingface_hub.HfApi()._validate_yaml(str(card), repo_type=repo_type or card.repo_type)

        monkeypatch.setattr(RepoCard, "validate", validate)
        yield server
        assert server.unknown_requests == [], "the client used endpoints the fake Hub does not serve"


# ---------------------------------------------------------------------------------------------------------------
# Checks with a clear message.


@pytest.mark.parametrize("repo_id", ["rfmp_lasa_sshape", "alice/team/rfmp", "alice/", "/rfmp", "alice/bad name", ""])
def test_check_repo_id_rejects_malformed_ids(repo_id):
    with pytest.raises(ValueError, match=r"--policy.repo_id must have the form USER/NAME"):
        checks.check_repo_id(repo_id, "--policy.repo_id")


def test_check_repo_id_accepts_user_slash_name():
    assert checks.check_repo_id("alice/rfmp_lasa-sshape.v1", "--repo-id") == "alice/rfmp_lasa-sshape.v1"


def test_check_token_says_how_to_log_in(no_token):
    with pytest.raises(checks.MissingHubTokenError, match=r"hf auth login.*HF_TOKEN.*--policy.push_to_hub=false"):
        checks.check_push_settings(RFMPConfig(push_to_hub=True, repo_id="alice/rfmp"))
    checks.check_push_settings(RFMPConfig(push_to_hub=False, repo_id="alice/rfmp"))  # nothing to check without a push
    checks.check_push_settings(RFMPConfig())  # push_to_hub defaults to True; LeRobot itself asks for the repo_id


def test_check_push_settings_checks_the_repo_id_first(no_token):
    with pytest.raises(ValueError, match="USER/NAME"):
        checks.check_push_settings(RFMPConfig(push_to_hub=True, repo_id="rfmp"))


def test_loading_a_checkpoint_of_another_policy_type_says_so(tmp_path):
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig

    from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

    ACTConfig(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (2,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
        device="cpu",
    ).save_pretrained(tmp_path)
    with pytest.raises(TypeError, match="'act' policy"):
        RFMPPolicy.from_pretrained(tmp_path)


def test_convert_push_fails_before_converting(no_token, tmp_path, capsys):
    root = tmp_path / "dataset"
    for argv, message in (
        (["--push-to-hub"], "--push-to-hub needs --repo-id USER/NAME"),
        (["--push-to-hub", "--repo-id", "lasa_sshape"], "--repo-id must have the form USER/NAME"),
        (["--push-to-hub", "--repo-id", "alice/lasa_sshape"], "hf auth login"),
    ):
        with pytest.raises(SystemExit):
            convert_module.main(["--shape", "Sshape", "--variant", "euclidean", "--root", str(root), *argv])
        assert message in capsys.readouterr().err
        assert not root.exists()


# ---------------------------------------------------------------------------------------------------------------
# Dataset push (in process).


def test_convert_lasa_pushes_the_dataset_with_its_card(fake_hub, tmp_path):
    repo_id = "alice/lasa_sshape_sphere"
    root = tmp_path / "sshape_sphere"
    argv = ["--shape", "Sshape", "--variant", "sphere", "--root", str(root), "--no-images"]
    convert_module.main([*argv, "--repo-id", repo_id, "--push-to-hub"])

    repo = fake_hub.repo(repo_id, "dataset")
    local_files = {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}
    assert local_files <= set(repo.files), "every file of the dataset is uploaded"
    assert repo.files["meta/info.json"] == (root / "meta" / "info.json").read_bytes()
    assert "v3.0" in repo.tags, "tagged with the codebase version, as LeRobot's loader expects"

    card = repo.files["README.md"].decode()
    assert card in fake_hub.validated_cards
    metadata = RepoCard(card).data
    assert metadata.license == "other" and {"LeRobot", "lasa", "sphere"} <= set(metadata.tags)
    for text in (
        "bitbucket.org/khansari/lasahandwritingdataset",  # source
        "Public Domain",  # licence
        "p = (s (x - m), 1) / ||(s (x - m), 1)||",  # projection
        "observation.state",  # features, from meta/info.json
        '"names": [\n                "x",\n                "y",\n                "z"',
        "Khansari-Zadeh",
    ):
        assert text in card, text


# ---------------------------------------------------------------------------------------------------------------
# Policy push at the end of training, loading by repo id, lerobot-eval (subprocesses).


def _subprocess_env(hf_home: Path, **extra: str) -> dict[str, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HOME": str(hf_home), "WANDB_MODE": "disabled", **extra}
    for name in ("HF_TOKEN", "HUGGING_FACE_HUB_TOKEN", "HF_HUB_CACHE", "HF_ENDPOINT"):
        if name not in extra:
            env.pop(name, None)  # nothing of the user's: no token, no cache, the real endpoint
    return env


def _train_with_repo_id(dataset_root: Path, output_dir: Path, *extra: str) -> list[str]:
    """A short `lerobot-train` of RFMP on a converted dataset that pushes to POLICY_REPO at the end."""
    return [
        str(BIN / "lerobot-train"),
        "--policy.type=rfmp",
        f"--policy.repo_id={POLICY_REPO}",
        "--dataset.repo_id=local/lasa_sshape_euclidean",
        f"--dataset.root={dataset_root}",
        "--policy.device=cpu",
        "--steps=6",
        "--env_eval_freq=0",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={output_dir}",
        *extra,
    ]


@dataclass
class PushedPolicy:
    hub: FakeHub  # stopped; its records stay
    checkpoint: Path  # the local pretrained_model directory of the last checkpoint
    hf_home: Path


@pytest.fixture(scope="module")
def pushed_policy(tmp_path_factory, sshape_dataset) -> PushedPolicy:
    """A 6-step `lerobot-train --policy.repo_id=alice/rfmp_lasa_sshape` run that pushed to a FakeHub."""
    tmp_path = tmp_path_factory.mktemp("pushed_policy")
    dataset_root = sshape_dataset("euclidean", images=False)
    train_dir = tmp_path / "train"
    with FakeHub() as server:
        env = _subprocess_env(
            tmp_path / "hf_home", HF_ENDPOINT=server.url, HF_TOKEN="hf_dummy_token", HF_HUB_OFFLINE="0"
        )
        run(
            *_train_with_repo_id(
                dataset_root,
                train_dir,
                "--policy.references_per_sample=4",
                "--policy.context_window=8",
                "--batch_size=4",
                "--save_freq=6",
                "--log_freq=6",
                "--seed=3",
            ),
            env=env,
            timeout=SUBPROCESS_TIMEOUT_S,
        )
    return PushedPolicy(server, train_dir / "checkpoints" / "last" / "pretrained_model", tmp_path / "hf_home")


@pytest.mark.slow
def test_end_of_training_push_uploads_a_complete_checkpoint(pushed_policy):
    server, checkpoint = pushed_policy.hub, pushed_policy.checkpoint
    assert server.unknown_requests == [] and server.unauthorized_requests == []
    repo = server.repo(POLICY_REPO)
    assert len(repo.commits) == 3, "the policy, then the preprocessor, then the postprocessor"
    local_files = {p.name for p in checkpoint.iterdir()}
    assert local_files | {"README.md"} == set(repo.files), "weights, configs, card and both processors with stats"
    for name in local_files - {"model.safetensors"}:
        assert repo.files[name] == (checkpoint / name).read_bytes(), name
    pushed, local = safetensors_load(repo.files["model.safetensors"]), load_file(str(checkpoint / "model.safetensors"))
    assert pushed.keys() == local.keys() and any(key.startswith("ema_model.") for key in pushed)
    for key in local:
        torch.testing.assert_close(pushed[key], local[key], rtol=0, atol=0, msg=key)


@pytest.mark.slow
def test_end_of_training_push_writes_the_rfmp_model_card(pushed_policy):
    card = pushed_policy.hub.repo(POLICY_REPO).files["README.md"].decode()
    assert card in pushed_policy.hub.validated_cards, "the README metadata was validated by the (fake) Hub"
    metadata = RepoCard(card).data
    assert metadata.library_name == "lerobot" and metadata.datasets == ["local/lasa_sshape_euclidean"]
    assert {"rfmp", "robotics", "flow-matching"} <= set(metadata.tags)
    for text in (
        "Riemannian Flow Matching Policy",
        "`manifold=euclidean`",
        "| Prediction horizon (T_a, `horizon`) | 16 |",
        "| Executed actions per chunk (T_e, `n_action_steps`) | 1 |",
        "executes the first action of its 16 actions before planning again",
        "| Context window (`context_window`) | 8 |",
        "| EMA decay (updates so far) | 0.999 (6) |",
        "| `observation.state` | input | `(2,)` | MIN_MAX |",
        "`local/lasa_sshape_euclidean`",
        '"Draw the LASA Sshape on the plane"',
        "| Steps | 6 |",
        "| Seed | 3 |",
        f"lerobot-eval --policy.path={POLICY_REPO} --env.type=lasa --env.task=Sshape --env.variant=euclidean",
        f'RFMPPolicy.from_pretrained("{POLICY_REPO}")',
        "No evaluation results",
    ):
        assert text in card, text


@pytest.mark.slow
def test_policy_loaded_by_repo_id_acts_like_the_local_checkpoint(pushed_policy, tmp_path, monkeypatch):
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

    hub_cache = tmp_path / "hub_cache"
    pushed_policy.hub.populate_cache(hub_cache, POLICY_REPO)
    monkeypatch.setattr(hub_constants, "HF_HUB_CACHE", str(hub_cache))
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", True)
    rollouts = []
    for source in (str(pushed_policy.checkpoint), POLICY_REPO):
        policy = RFMPPolicy.from_pretrained(source)
        assert int(policy.ema_updates) == 6
        preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=source)
        torch.manual_seed(0)
        policy.reset()
        state, actions = torch.tensor([[-40.0, 30.0]]), []
        for _ in range(6):  # closed loop: each action is the next state
            state = postprocessor(policy.select_action(preprocessor({"observation.state": state})))
            actions.append(state)
        rollouts.append(torch.cat(actions))
    torch.testing.assert_close(rollouts[0], rollouts[1], rtol=0, atol=0)


@pytest.mark.slow
def test_lerobot_eval_by_repo_id_and_results_on_the_card(pushed_policy, tmp_path, monkeypatch):
    hf_home = tmp_path / "hf_home"
    pushed_policy.hub.populate_cache(hf_home / "hub", POLICY_REPO)
    eval_dir = tmp_path / "eval"
    eval_command = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={POLICY_REPO}",
        "--env.type=lasa",
        "--env.task=Sshape",
        "--env.episode_length=12",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        "--seed=0",
        f"--output_dir={eval_dir}",
    ]
    run(*eval_command, env=_subprocess_env(hf_home, HF_HUB_OFFLINE="1"), timeout=SUBPROCESS_TIMEOUT_S)
    eval_info = json.loads((eval_dir / "eval_info.json").read_text())
    assert eval_info["overall"]["n_episodes"] == 1

    # `lerobot-rfmp-push-eval-results` rewrites the card of the pushed policy with the results.
    repo = pushed_policy.hub.repo(POLICY_REPO)
    with FakeHub() as server:
        server.repos[("model", POLICY_REPO)] = copy.deepcopy(repo)
        monkeypatch.setattr(hub_constants, "ENDPOINT", server.url)
        monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", False)
        monkeypatch.setenv("HF_TOKEN", "hf_dummy_token")
        shown_command = " ".join(["lerobot-eval", *eval_command[1:-1]])
        push_eval_results_main(
            [
                *("--checkpoint", str(pushed_policy.checkpoint)),
                *("--eval-info", str(eval_dir / "eval_info.json")),
                *("--repo-id", POLICY_REPO, "--eval-command", shown_command),
            ]
        )
        assert server.unknown_requests == []
    updated = server.repo(POLICY_REPO)
    assert updated.commits[-1]["files"] == ["README.md"]
    card = updated.files["README.md"].decode()
    assert card in server.validated_cards
    assert f"| Success rate (%) | {eval_info['overall']['pc_success']:.1f} |" in card
    assert "| Episodes | 1 |" in card and shown_command in card
    assert "No evaluation results" not in card


@pytest.mark.slow
def test_training_with_a_repo_id_and_no_token_stops_before_training(sshape_dataset, tmp_path):
    dataset_root = sshape_dataset("euclidean", images=False)
    command = _train_with_repo_id(dataset_root, tmp_path / "train")
    env = _subprocess_env(tmp_path / "hf_home", HF_HUB_OFFLINE="1")
    output = run(*command, env=env, timeout=SUBPROCESS_TIMEOUT_S, fails=True)
    assert "hf auth login" in output and "--policy.push_to_hub=false" in output
    assert not (tmp_path / "train" / "checkpoints").exists()


def test_hub_command_checks_its_paths_before_anything_else(tmp_path, capsys):
    eval_info = tmp_path / "eval_info.json"
    eval_info.write_text("{}")
    for argv, message in [
        (["--checkpoint", str(tmp_path / "typo"), "--eval-info", str(eval_info)], "is not a saved policy directory"),
        (["--checkpoint", str(tmp_path), "--eval-info", str(eval_info)], "no config.json or model.safetensors"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            push_eval_results_main([*argv, "--repo-id", "user/name"])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("contents", "message"),
    [
        ("[]", "holds a JSON list, not lerobot-eval's results"),
        ("{}", "has no evaluated episodes ('n_episodes' of its overall results is None)"),
        ('{"per_episode": [1, 2, 3]}', "has no evaluated episodes"),
        ('{"overall": {"n_episodes": 0, "pc_success": 50.0}}', "'n_episodes' of its overall results is 0"),
        ('{"overall": {"n_episodes": 2, "pc_success": NaN}}', "has no success rate ('pc_success' of its overall"),
        ("{", "is not JSON"),
    ],
)
def test_hub_command_refuses_eval_results_without_episodes_or_a_success_rate(contents, message, tmp_path, capsys):
    checkpoint = tmp_path / "pretrained_model"
    checkpoint.mkdir()
    for name in ("config.json", "model.safetensors"):
        (checkpoint / name).write_text("{}")
    eval_info = tmp_path / "eval_info.json"
    eval_info.write_text(contents)
    with pytest.raises(SystemExit) as exit_info:
        push_eval_results_main(["--checkpoint", str(checkpoint), "--eval-info", str(eval_info), "--repo-id", "u/n"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"{eval_info} " in err and message in err and "Traceback" not in err
