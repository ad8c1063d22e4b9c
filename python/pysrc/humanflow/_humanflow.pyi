# Type stubs of the native module (the Rust side of the package). Use the wrappers in
# humanflow/__init__.py: they check and convert the arguments before these are called.
from typing import List, Optional, Tuple

import numpy as np
import numpy.typing as npt

__version__: str

def defaults() -> Tuple[int, int]: ...
def config_problems(config_json: str) -> List[str]: ...
def tensor_manifest(config_json: str) -> str: ...
def tensor_roots() -> List[str]: ...
def load(path: Optional[str] = None) -> NativeModel: ...

class NativeModel:
    @property
    def path(self) -> str: ...
    @property
    def adapter(self) -> str: ...
    @property
    def follow(self) -> Tuple[float, float]: ...
    def track(
        self,
        joints: npt.NDArray[np.float32],
        fps: float,
        scene: Optional[npt.NDArray[np.float32]],
        sensor: Tuple[float, float, float],
        samples: int,
        forecast: int,
        seed: int,
        observed: Optional[int],
        stride: int,
        follow_prior: Optional[float],
        follow_sigma: Optional[float],
    ) -> Tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        List[int],
    ]: ...

class NativeTracker:
    def __init__(
        self,
        model: NativeModel,
        history: int,
        samples: int,
        seed: int,
        follow_prior: Optional[float],
        follow_sigma: Optional[float],
    ) -> None: ...
    def push(
        self, joints: npt.NDArray[np.float32]
    ) -> Tuple[
        int,
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        int,
    ]: ...
    def reset(self) -> None: ...
    def set_scene(
        self, points: Optional[npt.NDArray[np.float32]], sensor: Tuple[float, float, float]
    ) -> None: ...

class NativePolicy:
    def __init__(self, policy: Optional[str], motion: Optional[str], samples: int) -> None: ...
    def act(
        self,
        state: List[float],
        goal: Tuple[float, float, float],
        observed: npt.NDArray[np.float32],
    ) -> Tuple[npt.NDArray[np.float64], bool, bool]: ...
