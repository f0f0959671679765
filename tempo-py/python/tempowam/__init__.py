"""tempowam: adaptive execution for World Action Models, from Python.

The executor with every scheme (fixed-k, TempoWAM, AAC, Auto-Horizon), the trained progress
monitor with its calibration, zoo and remote models, TempoBench tasks as gymnasium environments
(registered on import as ``tempowam/<task>-v0``), and models and environments written in Python.
docs/PYTHON.md in the repository is the guide.
"""

from tempowam import _native
from tempowam._native import (
    BackendError,
    CalibrationFileError,
    CapabilityError,
    Chunk,
    Config,
    ConfigError,
    Decision,
    DisconnectedError,
    Environment,
    EpisodeReport,
    Executor,
    FeatureDisabledError,
    InvalidTBarError,
    Model,
    ModelFileError,
    ModelSpec,
    MonitorOutputError,
    NonFiniteError,
    Observation,
    PythonError,
    RefusedError,
    RemoteError,
    RpmMonitor,
    Scheme,
    ShapeError,
    TempoError,
    TempoIOError,
    aac,
    auto_horizon,
    call_seed,
    fixed,
    runtimes,
    tempowam,
)

__version__ = _native.__version__

if hasattr(_native, "TempoBench"):
    from tempowam import gym as _gym
    from tempowam._native import TempoBench

    _gym.register_all()

__all__ = [name for name in dir() if not name.startswith("_")]
