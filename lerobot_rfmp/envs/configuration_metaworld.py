"""LeRobot configuration of the MetaWorld state environment (`--env.type=metaworld_state`)."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_rfmp.envs.metaworld_env import DEFAULT_RENDER_SIZE, METAWORLD_FPS, METAWORLD_GYM_ID, check_obs_type
from lerobot_rfmp.policy.validation import config_errors_logged


@EnvConfig.register_subclass("metaworld_state")
@dataclass
class MetaWorldStateEnvConfig(EnvConfig):
    """MetaWorld's task `task` observed through its state, `lerobot_rfmp/MetaWorldState-v0` (see
    `lerobot_rfmp.envs.metaworld_env.MetaWorldStateEnv`). Needs this package's `metaworld` extra.

    Args:
        task: A MetaWorld v3 task, e.g. "reach-v3" (`lerobot_rfmp.metaworld.tasks.TASK_NAMES`; the MT10 tasks are
            `MT10_TASKS`).
        fps: Steps per second: MetaWorld's 80 (None takes it; another value is an error, since one step of the
            environment is one step of the recorded datasets).
        episode_length: Steps per episode. None takes the task's `max_path_length` in MetaWorld (500 for every v3
            task), the length of MetaWorld's own evaluation; a shorter one is allowed, a longer one is an error
            (MetaWorld stops its episodes there).
        obs_type: "state" (`agent_pos` -> `observation.state`) or "environment_state_agent_pos" (also a copy of it
            as `observation.environment_state`, for LeRobot's diffusion policy).
        render_mode: "rgb_array" renders the videos of `lerobot-eval` (needs an OpenGL backend: MUJOCO_GL=egl or
            osmesa without a display; slow on a CPU without a GPU); None renders nothing
            (`--env.render_mode=null`: the videos are black), for machines that cannot render and for fast
            evaluations.
        render_size: Width and height of the pictures, in pixels.
    """

    task: str | None = "reach-v3"
    fps: int | None = None
    episode_length: int | None = None
    obs_type: str = "state"
    render_mode: str | None = "rgb_array"
    render_size: int = DEFAULT_RENDER_SIZE
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE}
    )

    def __post_init__(self):
        with config_errors_logged("MetaWorldStateEnvConfig"):
            self._check_settings()
        from lerobot_rfmp.metaworld.tasks import ACTION_DIM, STATE_DIM

        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
        if self.obs_type == "environment_state_agent_pos":
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(STATE_DIM,))

    def _check_settings(self) -> None:
        """Check every setting; set `fps` and `episode_length` from MetaWorld where they are None."""
        # MetaWorld loads when the environment type is chosen, not when `lerobot_rfmp` registers it.
        from lerobot_rfmp.metaworld.tasks import check_task, max_path_length

        max_length = max_path_length(check_task(self.task))
        check_obs_type(self.obs_type)
        if self.fps is not None and self.fps != METAWORLD_FPS:
            raise ValueError(f"`fps` must be MetaWorld's {METAWORLD_FPS} (or None). Got {self.fps}.")
        self.fps = METAWORLD_FPS
        if self.episode_length is not None and not 1 <= self.episode_length <= max_length:
            raise ValueError(
                f"`episode_length` must be in [1, {max_length}] ({self.task}'s max_path_length) or None. "
                f"Got {self.episode_length}."
            )
        self.episode_length = self.episode_length or max_length
        if self.render_size < 1:
            raise ValueError(f"`render_size` must be at least 1. Got {self.render_size}.")

    @property
    def package_name(self) -> str:
        return "lerobot_rfmp.envs"

    @property
    def gym_id(self) -> str:
        return METAWORLD_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "render_size": self.render_size,
            "max_episode_steps": self.episode_length,
        }
