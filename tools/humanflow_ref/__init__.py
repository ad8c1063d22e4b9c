"""PyTorch reference of HumanFlow (SPEC §2–§4, §8): the model the training code trains and the
engine reproduces. State-dict names follow SPEC §8 exactly."""

from .config import default_config, small_config, with_path, SMPL_JOINTS  # noqa: F401
from .model import expected_tensors, HumanFlow, MotionEncoder, MotionDecoder, SceneEncoder, Denoiser, Policy  # noqa: F401
from .sampling import sample_latent, policy_act  # noqa: F401
