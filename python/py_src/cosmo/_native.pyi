# Hand-written stub for the compiled module `cosmo._native` (python/src/*.rs).
# Signatures and defaults follow the Rust `#[pyo3(signature = ...)]` and
# `#[pymethods]`; checked against the built module by mypy's stubtest
# (tests/test_stubs.py). The classes are defined here, where they live at
# runtime; `cosmo` and `MatterSim` re-export them.

from os import PathLike
from pathlib import Path
from typing import (
    Any,
    Dict,
    Iterable,
    List,
    Literal,
    Mapping,
    Optional,
    Sequence,
    Tuple,
    TypedDict,
    Union,
    final,
    overload,
)

import numpy as np
import numpy.typing as npt
from typing_extensions import TypeAlias

__all__ = [
    "__version__",
    "DataError",
    "NotFoundError",
    "Simulator",
    "SimState",
    "ViewPoint",
    "score",
    "Env",
    "Tokenizer",
    "Agent",
    "synth",
]

__version__: str

# A path argument: Rust `PathBuf` takes a str or an os.PathLike of str.
_StrPath: TypeAlias = Union[str, PathLike[str]]

# ---------------------------------------------------------------- errors

class DataError(ValueError):
    """A file is readable but its content is wrong; `.path` names the file and `.key` the item."""

    # Set on every DataError cosmo raises ("" when there is no file or item).
    path: str
    key: str

class NotFoundError(LookupError):
    """A scan, viewpoint or id that the data does not hold."""

# ------------------------------------------------------------- MatterSim

# The batched (v0.2+) lists or, v0.1, one value.
_Strs: TypeAlias = Union[str, Sequence[str]]
_Nums: TypeAlias = Union[float, Sequence[float]]
_Ints: TypeAlias = Union[int, Sequence[int]]

@final
class ViewPoint:
    @property
    def viewpointId(self) -> str: ...
    @property
    def ix(self) -> int: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def z(self) -> float: ...
    @property
    def rel_heading(self) -> float: ...
    @property
    def rel_elevation(self) -> float: ...
    @property
    def rel_distance(self) -> float: ...
    @property
    def point(self) -> List[float]: ...

@final
class SimState:
    @property
    def scanId(self) -> str: ...
    @property
    def step(self) -> int: ...
    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def depth(self) -> npt.NDArray[np.uint16]: ...
    @property
    def location(self) -> ViewPoint: ...
    @property
    def heading(self) -> float: ...
    @property
    def elevation(self) -> float: ...
    @property
    def viewIndex(self) -> int: ...
    @property
    def navigableLocations(self) -> List[ViewPoint]: ...

@final
class Simulator:
    def __new__(cls) -> Simulator: ...
    def setDatasetPath(self, path: _StrPath) -> None: ...
    def setNavGraphPath(self, path: _StrPath) -> None: ...
    def setRenderingEnabled(self, value: bool) -> None: ...
    def setCameraResolution(self, width: int, height: int) -> None: ...
    def setCameraVFOV(self, vfov: float) -> None: ...
    def setElevationLimits(self, min: float, max: float) -> bool: ...
    def setDiscretizedViewingAngles(self, value: bool) -> None: ...
    def setRestrictedNavigation(self, value: bool) -> None: ...
    def setPreloadingEnabled(self, value: bool) -> None: ...
    def setDepthEnabled(self, value: bool) -> None: ...
    def setBatchSize(self, size: int) -> None: ...
    def setCacheSize(self, size: int) -> None: ...
    def setSeed(self, seed: int) -> None: ...
    def initialize(self) -> None: ...
    def init(self) -> None: ...
    def newEpisode(
        self, scan_ids: _Strs, viewpoint_ids: _Strs, headings: _Nums, elevations: _Nums
    ) -> None: ...
    def newRandomEpisode(self, scan_ids: _Strs) -> None: ...
    # A list of live states after initialize(); one snapshot after v0.1's init().
    def getState(self) -> Union[List[SimState], SimState]: ...
    def makeAction(self, index: _Ints, heading: _Nums, elevation: _Nums) -> None: ...
    def close(self) -> None: ...
    def resetTimers(self) -> None: ...
    def timingInfo(self) -> str: ...

# ----------------------------------------------------------------- score

# One prediction in the official format, as Env.predictions() returns it.
class _PredictionBase(TypedDict):
    instr_id: str
    # [[viewpoint, heading, elevation], ...]
    trajectory: List[List[Union[str, float]]]

class _Prediction(_PredictionBase, total=False):
    # REVERIE, once set_objects() or Agent.finish() recorded one.
    predObjId: Union[str, int]

# A prediction file, or a list (or tuple) of prediction dicts in the official
# format {"instr_id", "trajectory", "predObjId"?} (as Env.predictions()
# returns them) or DUET's. Only list and tuple are read as items.
_Preds: TypeAlias = Union[
    _StrPath,
    List[_Prediction],
    List[Dict[str, Any]],
    Tuple[Mapping[str, Any], ...],
]
# Rates x100 and metres, by metric name.
_Means: TypeAlias = Dict[str, float]
# {"instr_id": str, <metric>: fraction, ...}
_Row: TypeAlias = Dict[str, Any]

@overload
def score(
    task: str,
    connectivity: _StrPath,
    annotations: _StrPath,
    preds: _Preds,
    bboxes: Optional[_StrPath] = None,
    per_item: Literal[False] = False,
) -> _Means: ...
@overload
def score(
    task: str,
    connectivity: _StrPath,
    annotations: _StrPath,
    preds: _Preds,
    bboxes: Optional[_StrPath],
    per_item: Literal[True],
) -> Tuple[_Means, List[_Row]]: ...
@overload
def score(
    task: str,
    connectivity: _StrPath,
    annotations: _StrPath,
    preds: _Preds,
    bboxes: Optional[_StrPath] = None,
    *,
    per_item: Literal[True],
) -> Tuple[_Means, List[_Row]]: ...
@overload
def score(
    task: str,
    connectivity: _StrPath,
    annotations: _StrPath,
    preds: _Preds,
    bboxes: Optional[_StrPath] = None,
    per_item: bool = False,
) -> Union[_Means, Tuple[_Means, List[_Row]]]: ...

# ------------------------------------------------------------------- Env

class _Candidates(TypedDict):
    viewpoint: List[str]
    node: npt.NDArray[np.int64]
    view_index: npt.NDArray[np.int64]
    heading: npt.NDArray[np.float64]
    elevation: npt.NDArray[np.float64]
    distance: npt.NDArray[np.float64]

class _Map(TypedDict):
    viewpoint: List[str]
    visited: npt.NDArray[np.bool_]
    ghost: npt.NDArray[np.bool_]
    current: int
    step: npt.NDArray[np.int64]
    distance: npt.NDArray[np.float32]

class _Observation(TypedDict):
    instr_id: str
    scan: str
    instruction: str
    viewpoint: str
    heading: float
    elevation: float
    view_index: int
    step: int
    done: bool
    candidates: _Candidates
    map: _Map

@final
class Env:
    def __new__(
        cls,
        connectivity: _StrPath,
        annotations: Union[_StrPath, Sequence[_StrPath]],
        task: Literal["r2r", "reverie"] = "r2r",
        bboxes: Optional[_StrPath] = None,
        batch_size: int = 32,
    ) -> Env: ...
    @staticmethod
    def from_specs(
        connectivity: _StrPath, specs: Iterable[Dict[str, Any]], batch_size: int = 32
    ) -> Env: ...
    def __len__(self) -> int: ...
    @property
    def batch_size(self) -> int: ...
    @property
    def instr_ids(self) -> List[str]: ...
    @property
    def done(self) -> npt.NDArray[np.bool_]: ...
    def reset(
        self,
        episodes: Union[str, int, Iterable[Union[str, int]], None] = None,
        batch_size: Optional[int] = None,
    ) -> List[_Observation]: ...
    def observe(self) -> List[_Observation]: ...
    def step(
        self, actions: Union[Iterable[Optional[int]], npt.NDArray[np.integer[Any]]]
    ) -> List[_Observation]: ...
    def expert_actions(self) -> npt.NDArray[np.int64]: ...
    def set_objects(self, objects: Iterable[Union[str, int, None]]) -> None: ...
    def trajectories(self) -> List[_Prediction]: ...
    def predictions(self) -> List[_Prediction]: ...
    def write_predictions(self, path: _StrPath, force: bool = False) -> None: ...

# ------------------------------------------------------------- Tokenizer

@final
class Tokenizer:
    # max_len defaults to the Rust constant MAX_INSTR_LEN, 200 (DUET's
    # max_instr_len); the runtime signature shows it as `...`, so must this.
    @staticmethod
    def from_vocab(path: _StrPath, max_len: int = 200) -> Tokenizer: ...
    @staticmethod
    def from_file(path: _StrPath, max_len: int = 200) -> Tokenizer: ...
    def encode(self, text: str) -> List[int]: ...
    @overload
    def encode_batch(self, texts: Sequence[str], pad: Literal[False] = False) -> List[List[int]]: ...
    @overload
    def encode_batch(
        self, texts: Sequence[str], pad: Literal[True]
    ) -> Tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]: ...
    @overload
    def encode_batch(
        self, texts: Sequence[str], pad: bool = False
    ) -> Union[List[List[int]], Tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]]: ...
    def decode(self, ids: Union[Sequence[int], npt.NDArray[np.integer[Any]]]) -> str: ...
    def token_to_id(self, token: str) -> Optional[int]: ...
    def id_to_token(self, id: int) -> Optional[str]: ...
    def save(self, path: _StrPath, force: bool = False) -> None: ...
    @property
    def max_len(self) -> int: ...
    @property
    def vocab_size(self) -> int: ...
    @property
    def pad_id(self) -> int: ...
    @property
    def unk_id(self) -> int: ...
    @property
    def cls_id(self) -> int: ...
    @property
    def sep_id(self) -> int: ...
    @property
    def mask_id(self) -> int: ...

# ----------------------------------------------------------------- Agent

@final
class Agent:
    @staticmethod
    def load(checkpoint: _StrPath, config: Optional[_StrPath] = None) -> Agent: ...
    @property
    def max_actions(self) -> int: ...
    def act(self, env: Env) -> npt.NDArray[np.int64]: ...
    def finish(self, env: Env) -> None: ...

# ----------------------------------------------------------------- synth

class _AnnotationFiles(TypedDict):
    r2r: Dict[str, Path]
    reverie: Dict[str, Path]

class _FeatureFiles(TypedDict):
    views: Path
    objects: Path

class _SynthSummary(TypedDict):
    out: Path
    scans: int
    viewpoints: int
    # Paths per split (train, val_seen, val_unseen, test).
    r2r: Dict[str, int]
    reverie: Dict[str, int]
    connectivity: Path
    # {"r2r"|"reverie": {split: file}}
    annotations: _AnnotationFiles
    bboxes: Path
    features: _FeatureFiles
    bbox_files: int
    view_datasets: int
    object_datasets: int

def synth(
    out: _StrPath,
    houses: int = 60,
    seed: int = 0,
    feature_dim: int = 768,
    logit_dim: int = 1000,
    train_paths: int = 30,
    unseen_paths: int = 20,
    vocab: Optional[_StrPath] = None,
    force: bool = False,
    aug_paths: int = 0,
    aug_houses: int = 0,
) -> _SynthSummary: ...
