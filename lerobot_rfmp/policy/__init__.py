"""The RFMP policy, laid out as LeRobot's policies are: the config (`configuration_rfmp`), the policy and its model
(`modeling_rfmp`) and the processor factory (`processor_rfmp`), over the vector field, the image encoder, the
training samples, the flow-matching loss, the training recipe, the config checks and the dataset's manifold
declaration."""

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.policy.processor_rfmp import make_rfmp_pre_post_processors

__all__ = ["RFMPConfig", "RFMPPolicy", "make_rfmp_pre_post_processors"]
