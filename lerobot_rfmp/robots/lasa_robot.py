"""The LASA system as a simulated LeRobot robot, for `lerobot-rollout --robot.type=lasa_sim`.

A position-controlled point on the manifold of a converted LASA dataset: the observation is the current position,
the action the next one, which the robot moves to at once (projected onto the manifold exactly as the LASA
environment steps, `lerobot_rfmp.envs.lasa_env.project_action`). The rollout's pace is `lerobot-rollout`'s own
control loop (`--fps`, the dataset's fps for a policy trained on it); the robot has no clock of its own.

The features are those of a state-only dataset (`lerobot-rfmp-convert-lasa --no-images`), one scalar per dimension
named after the dataset's names with LeRobot's `.pos` suffix (`x.pos`, `y.pos` on R^2; `qw.pos`, ... on
orientations): `lerobot-rollout` keeps only the `.pos` and `.vel` scalars of a robot, and joins them, in this order,
into `observation.state` and `action`, so that a policy trained on the dataset runs on the robot unchanged.
"""

import numpy as np
from lerobot.lerobot_types import RobotAction, RobotObservation
from lerobot.robots.robot import Robot
from lerobot.utils.constants import OBS_STATE
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_rfmp.datasets.convert_lasa import dataset_features
from lerobot_rfmp.envs.lasa_env import LasaEnv, project_action
from lerobot_rfmp.robots.configuration_lasa_robot import LasaRobotConfig


def lasa_environment(config: LasaRobotConfig) -> LasaEnv:
    """The LASA environment of the robot's shape, variant and starts: where the robot starts
    (`reset(seed=config.seed)`), its demonstrations and its success test (`reached_goal`)."""
    return LasaEnv(
        shape=config.shape,
        variant=config.variant,
        start=config.start,
        start_noise=config.start_noise,
        render_mode=None,
    )


class LasaRobot(Robot):
    """A simulated LASA robot (see the module docstring); `connect()` puts it at its start."""

    config_class = LasaRobotConfig
    name = "lasa_sim"

    def __init__(self, config: LasaRobotConfig):
        super().__init__(config)
        self.config = config
        self._env = lasa_environment(config)
        names = dataset_features(config.variant, images=False)[OBS_STATE]["names"]
        self._keys = [f"{name}.pos" for name in names]
        self._position: np.ndarray | None = None
        self.demo_index: int | None = None
        """The demonstration whose start the robot started from (None before the first `connect()`)."""

    @property
    def observation_features(self) -> dict[str, type]:
        return dict.fromkeys(self._keys, float)

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(self._keys, float)

    @property
    def is_connected(self) -> bool:
        return self._position is not None

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        """Put the robot at its start (see `LasaRobotConfig.start`); there is nothing to calibrate."""
        observation, info = self._env.reset(seed=self.config.seed)
        self._position = observation["agent_pos"]
        self.demo_index = info["demo_index"]

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: the simulated robot is exact."""

    def configure(self) -> None:
        """Nothing to configure."""

    @check_if_not_connected
    def get_observation(self) -> RobotObservation:
        return {key: float(value) for key, value in zip(self._keys, self._position, strict=True)}

    @check_if_not_connected
    def send_action(self, action: RobotAction) -> RobotAction:
        """Move to the position `action` names (every key of `action_features`), projected onto the manifold;
        returns the position moved to. Raises ValueError for other keys, values that are not real numbers, or
        what `project_action` refuses (not finite, beyond float32, a zero sphere or quaternion part)."""
        if set(action) != set(self._keys):
            raise ValueError(
                f"The action must have exactly the keys {self._keys} (`action_features`). Got {sorted(action)}."
            )
        try:
            values = [float(action[key]) for key in self._keys]
        except (TypeError, ValueError) as error:
            raise ValueError(f"The action's values must be real numbers. Got {action}.") from error
        position = project_action(values, self.config.variant, len(self._keys))
        # Kept in float32, the precision of the datasets and of the environment's observations.
        self._position = position.astype(np.float32)
        return {key: float(value) for key, value in zip(self._keys, self._position, strict=True)}

    @check_if_not_connected
    def disconnect(self) -> None:
        self._position = None
