"""phri_sim: a MuJoCo testbed for contact-rich physical human-robot interaction.

It reproduces the system and the three experiments of Niaz, Erzin and Basdogan (adaptive admittance control for
collaborative drilling via subtask detection and motion estimation with deep learning): a KUKA LBR iiwa 7 with a
handle, two force/torque sensors and a drill, under 500 Hz admittance control, guided by stochastic virtual subjects
toward a spring workpiece or a plywood board.

The flat API below covers the common uses; the submodules hold the rest. Command-line entry points:
``python -m phri_sim.run_experiment {A,B,C,quick}``, ``python -m phri_sim.calibrate``, ``python -m phri_sim.bench``,
``python -m phri_sim.figures``, ``python -m phri_sim.subjects {list,sample}``.
"""

from phri_sim import _numba_cache

_numba_cache.configure()  # before any module with kernels is imported: see phri_sim._numba_cache

from phri_sim._version import __version__
from phri_sim.admittance import DampingLevels, DampingSchedule, zoh_coefficients
from phri_sim.data import Run, load_run
from phri_sim.drilling import SpindleConfig
from phri_sim.errors import ConfigError, DatasetError, MissingDependencyError, ModelFileError, PhriSimError
from phri_sim.experiments import ExperimentDef, TrialSpec, load_experiment, target_diameter_m
from phri_sim.human import Cues
from phri_sim.ik import IKConfig
from phri_sim.policies import DampingPolicy, FixedDamping, RuleBasedDetector
from phri_sim.protocol import Phase, ProtocolConfig
from phri_sim.safety import SafetyLimits, StopReason
from phri_sim.scene import SceneConditions, build_model
from phri_sim.sensing import SensorConfig
from phri_sim.simulation import Simulation
from phri_sim.subjects import Population, SubjectParams, load_population, load_subjects
from phri_sim.testbed import SIGNAL_COLUMNS, Testbed, TestbedConfig
from phri_sim.trial import TrialResult, run_trial

__all__ = [
    "SIGNAL_COLUMNS",
    "ConfigError",
    "Cues",
    "DampingLevels",
    "DampingPolicy",
    "DampingSchedule",
    "DatasetError",
    "ExperimentDef",
    "FixedDamping",
    "IKConfig",
    "MissingDependencyError",
    "ModelFileError",
    "Phase",
    "PhriSimError",
    "Population",
    "ProtocolConfig",
    "RuleBasedDetector",
    "Run",
    "SafetyLimits",
    "SceneConditions",
    "SensorConfig",
    "Simulation",
    "SpindleConfig",
    "StopReason",
    "SubjectParams",
    "Testbed",
    "TestbedConfig",
    "TrialResult",
    "TrialSpec",
    "__version__",
    "build_model",
    "load_experiment",
    "load_population",
    "load_run",
    "load_subjects",
    "run_trial",
    "target_diameter_m",
    "zoh_coefficients",
]
