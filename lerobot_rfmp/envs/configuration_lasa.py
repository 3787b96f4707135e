"""LeRobot configuration of the LASA environment (`--env.type=lasa`)."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGE, OBS_IMAGES, OBS_STATE

from lerobot_rfmp.envs.lasa_env import (
    DEFAULT_EPISODE_LENGTH,
    LASA_GYM_ID,
    SETTING_INTERVALS,
    STARTS,
    check_cameras,
    check_obs_type,
    check_settings,
)
from lerobot_rfmp.lasa import LasaDemonstrations, load_demonstrations
from lerobot_rfmp.lasa.rendering import OBSERVATION_SIZE
from lerobot_rfmp.policy.validation import config_errors_logged, lerobot_cli_integer

# LeRobot's evaluation command: `_checked_demonstrations` reads its `--eval.n_episodes`.
_EVALUATING_PROGRAMS = ("lerobot-eval", "lerobot_eval")


@EnvConfig.register_subclass("lasa")
@dataclass
class LasaEnvConfig(EnvConfig):
    """The LASA handwriting environment `lerobot_rfmp/LASA-v0` (see `lerobot_rfmp.envs.lasa_env.LasaEnv`).

    Args:
        task: The LASA shape, one of `lerobot_rfmp.lasa.AVAILABLE_SHAPES` (e.g. "Sshape", "WShape", "Multi_L").
        fps: Steps per second. None takes the demonstrations' rate (the fps of the converted dataset); another value
            is an error, since one step of the environment is one step of the dataset.
        variant: "euclidean" (positions in millimetres on R^2), "sphere" (unit vectors of S^2), "orientation"
            (unit quaternions (qw, qx, qy, qz) of S^3; policy manifold "sphere") or "pose" ([x, y, z, qw, qx, qy,
            qz, gripper]; policy manifold "euclidean:3,sphere:4,euclidean:1"), see `lerobot_rfmp.lasa.poses`. The
            last two are state-only.
        start: "demo" starts from the demonstrations' own starts (demonstration `seed % n_demos` when reset with a
            seed, else in turn); "random" from a random demonstration's start plus Gaussian noise.
        start_noise: Standard deviation of the "random" start noise, as a fraction of the demonstrations' extent
            (their largest distance to the goal).
        episode_length: Steps per episode. The default, 200 demonstration steps plus 50, checks that the motion
            stays at the goal after the demonstrations end.
        goal_tolerance: Success radius around the goal at the last step, as a fraction of the extent.
        obs_type: "state" (`agent_pos` -> `observation.state`), "pixels" (`pixels` -> `observation.image`, 48x48
            grayscale in three channels), "pixels_agent_pos" (both) or "environment_state_agent_pos" (the state
            and a copy of it as `observation.environment_state`, for LeRobot's diffusion policy). "orientation"
            and "pose" take "state" or "environment_state_agent_pos" only.
        render_mode: "rgb_array", for the videos of `lerobot-eval`.
        cameras: RGB cameras instead of the 48x48 picture with the pixel `obs_type`s: "full" and/or "wrist"
            (`pixels/<camera>` -> `observation.images.<camera>`, as `lerobot-rfmp-convert-lasa --cameras` writes
            them); None: the 48x48 picture.
        image_size: The cameras' side in pixels.
    """

    task: str | None = "Sshape"
    fps: int | None = None
    variant: str = "euclidean"
    start: str = "demo"
    start_noise: float = 0.05
    episode_length: int = DEFAULT_EPISODE_LENGTH
    goal_tolerance: float = 0.02
    obs_type: str = "state"
    render_mode: str = "rgb_array"
    cameras: list[str] | None = None
    image_size: int = 96
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "pixels": OBS_IMAGE,
            "environment_state": OBS_ENV_STATE,
        }
    )

    def __post_init__(self):
        with config_errors_logged("LasaEnvConfig"):
            demos = self._checked_demonstrations()
        self.fps = demos.fps
        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(demos.dim,))
        if self.obs_type in ("state", "pixels_agent_pos", "environment_state_agent_pos"):
            self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(demos.dim,))
        if self.obs_type == "environment_state_agent_pos":
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(demos.dim,))
        if self.obs_type in ("pixels", "pixels_agent_pos") and self.cameras is None:
            self.features["pixels"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(OBSERVATION_SIZE, OBSERVATION_SIZE, 3)
            )
        elif self.obs_type in ("pixels", "pixels_agent_pos"):
            for name in self.cameras:
                self.features[f"pixels/{name}"] = PolicyFeature(
                    type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)
                )
                self.features_map[f"pixels/{name}"] = f"{OBS_IMAGES}.{name}"

    def _checked_demonstrations(self) -> LasaDemonstrations:
        """The demonstrations of `task` on `variant`, after checking every setting against them."""
        check_settings({name: getattr(self, name) for name in SETTING_INTERVALS})
        episodes = lerobot_cli_integer(_EVALUATING_PROGRAMS, "eval.n_episodes")
        if episodes is not None and episodes < 1:
            raise ValueError(
                f"`--eval.n_episodes` is {episodes}: LeRobot would evaluate no episode in the LASA environment (and "
                "report it as `n_envs`, the batch of environments it makes from it). Pass --eval.n_episodes=N with "
                "N >= 1."
            )
        check_obs_type(self.variant, self.obs_type)
        check_cameras(self.obs_type, self.cameras, self.image_size)
        if self.start not in STARTS:
            raise ValueError(f"`start` must be one of {STARTS}. Got {self.start!r}.")
        demos = load_demonstrations(self.task, self.variant)
        if self.fps is not None and self.fps != demos.fps:
            raise ValueError(f"`fps` must be the demonstrations' rate {demos.fps} (or None). Got {self.fps}.")
        return demos

    @property
    def package_name(self) -> str:
        return "lerobot_rfmp.envs"

    @property
    def gym_id(self) -> str:
        return LASA_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "shape": self.task,
            "variant": self.variant,
            "obs_type": self.obs_type,
            "start": self.start,
            "start_noise": self.start_noise,
            "episode_length": self.episode_length,
            "goal_tolerance": self.goal_tolerance,
            "render_mode": self.render_mode,
            "cameras": self.cameras,
            "image_size": self.image_size,
            "max_episode_steps": self.episode_length,
        }
