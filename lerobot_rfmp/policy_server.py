"""`lerobot-rfmp-policy-server`: LeRobot's asynchronous-inference policy server, serving RFMP.

LeRobot's server (`python -m lerobot.async_inference.policy_server`) loads whatever policy a robot client names,
but only from its hard-coded `SUPPORTED_POLICIES` list, and it imports no third-party plugin. This command takes
the same flags (`PolicyServerConfig`), registers the plugin (by importing it), adds `rfmp` to that list and serves
`RFMPPolicyServer`: LeRobot's server, which also hands the policy the control step of each observation (the
timestep the robot client stamps it with) as the batch's `index`. RFMP numbers its observation history by it
(`RFMPPolicy.predict_action_chunk`), since the server calls the policy once per chunk, not once per step.

    lerobot-rfmp-policy-server --host=127.0.0.1 --port=8080 --fps=43
    python -m lerobot.async_inference.robot_client --server_address=127.0.0.1:8080 --robot.type=lasa_sim \\
        --policy_type=rfmp --pretrained_name_or_path=CHECKPOINT --actions_per_chunk=16 --fps=43
"""

from concurrent import futures
from dataclasses import asdict
from pprint import pformat

import draccus
import torch

from lerobot_rfmp.policy.modeling_rfmp import FRAME_INDEX, RFMPPolicy  # importing the package registers RFMP

try:
    import grpc
    from lerobot.async_inference import constants
    from lerobot.async_inference.configs import PolicyServerConfig
    from lerobot.async_inference.helpers import TimedAction, TimedObservation
    from lerobot.async_inference.policy_server import PolicyServer
    from lerobot.transport import services_pb2_grpc
except ImportError as error:  # gRPC is in the `async` extra only
    raise ImportError(
        f"`lerobot-rfmp-policy-server` needs LeRobot's asynchronous inference ({error}): install this package with "
        "its `async` extra (`pip install 'lerobot_policy_rfmp[async]'`, or `uv sync --extra async`)."
    ) from error

# As LeRobot's own server: one worker per client call in flight.
MAX_WORKERS = 4


class RFMPPolicyServer(PolicyServer):
    """LeRobot's `PolicyServer`, with each observation's control step in the batch the policy is given
    (`FRAME_INDEX`): LeRobot's server hands the policy only the observation's state, images and task."""

    def _predict_action_chunk(self, observation_t: TimedObservation) -> list[TimedAction]:
        # Read by `_get_action_chunk`, which LeRobot's method calls; one chunk at a time, as the policy's state
        # requires anyway (the client asks for the next chunk once it has the last one).
        self._observation_step = observation_t.get_timestep()
        return super()._predict_action_chunk(observation_t)

    def _get_action_chunk(self, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        step = torch.tensor([self._observation_step], device=self.device)
        return super()._get_action_chunk({**observation, FRAME_INDEX: step})


def accept_rfmp() -> None:
    """Let LeRobot's server load RFMP: it refuses a policy type missing from its hard-coded `SUPPORTED_POLICIES`
    (which lists only LeRobot's own chunking policies), so `rfmp` is added to that list, the one the server checks."""
    if RFMPPolicy.name not in constants.SUPPORTED_POLICIES:
        constants.SUPPORTED_POLICIES.append(RFMPPolicy.name)


@draccus.wrap()
def serve(cfg: PolicyServerConfig) -> None:
    """Serve `RFMPPolicyServer` on `cfg.host:cfg.port` until interrupted, as LeRobot's `serve` does."""
    policy_server = RFMPPolicyServer(cfg)
    policy_server.logger.info(pformat(asdict(cfg)))
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=MAX_WORKERS))
    services_pb2_grpc.add_AsyncInferenceServicer_to_server(policy_server, server)
    server.add_insecure_port(f"{cfg.host}:{cfg.port}")
    policy_server.logger.info(f"PolicyServer started on {cfg.host}:{cfg.port} (RFMP accepted)")
    server.start()
    server.wait_for_termination()


def main() -> None:
    accept_rfmp()
    serve()


if __name__ == "__main__":
    main()
