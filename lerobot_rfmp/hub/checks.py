"""Checks that fail before a push, or before training that ends in one, and say what to do."""

from typing import Any

from huggingface_hub import get_token
from huggingface_hub.errors import HFValidationError
from huggingface_hub.utils import validate_repo_id

_REPO_ID_FORM = "USER/NAME (a Hub user or organization, a slash and a repository name, e.g. 'alice/rfmp_lasa_sshape')"


class MissingHubTokenError(RuntimeError):
    """Raised before a push when no Hugging Face token can be found."""


def check_repo_id(repo_id: str | None, option: str) -> str:
    """Return `repo_id` if it has the form USER/NAME that a push needs; `option` names the flag in the message.

    Raises:
        ValueError: if `repo_id` is missing, has no namespace, or holds characters the Hub rejects.
    """
    problem = None
    if not repo_id:
        problem = "it is missing"
    elif repo_id.count("/") != 1 or not all(repo_id.split("/")):
        problem = "it needs exactly one '/' between the namespace and the name"
    else:
        try:
            validate_repo_id(repo_id)
        except HFValidationError as error:
            problem = str(error).splitlines()[0]
    if problem is not None:
        raise ValueError(f"{option} must have the form {_REPO_ID_FORM}, but {problem}. Got {repo_id!r}.")
    return repo_id


def check_token(alternative: str) -> None:
    """Raise MissingHubTokenError, naming the ways to log in and `alternative`, if no Hub token is configured.

    The token is looked up as `huggingface_hub` does: the `HF_TOKEN` environment variable, then the token file
    written by `hf auth login`. Whether it may write to the repository is only known when the push happens.
    """
    if get_token() is None:
        raise MissingHubTokenError(
            "Pushing to the Hugging Face Hub needs an access token with write permission, and none was found. "
            "Log in with `hf auth login` (or set the HF_TOKEN environment variable to a token from "
            f"https://huggingface.co/settings/tokens), or {alternative}."
        )


def check_push_settings(config: Any) -> None:
    """Check a policy config's push settings before training, so a missing token fails now, not after training.

    Does nothing unless `config.push_to_hub` and `config.repo_id` are set (`push_to_hub` defaults to True; without
    a `repo_id` LeRobot's training config refuses to start by itself). Raises ValueError for a malformed `repo_id`
    and MissingHubTokenError without a token.
    """
    if not getattr(config, "push_to_hub", False) or getattr(config, "repo_id", None) is None:
        return
    check_repo_id(config.repo_id, "--policy.repo_id")
    check_token("train without pushing: --policy.push_to_hub=false")
