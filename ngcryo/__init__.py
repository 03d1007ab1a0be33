"""ngcryo: coupled freezing, finite-deformation mechanics and phase-field damage on NGSolve.

Implements the model of Saeedi, Devireddy & Kothari, J. Mech. Phys. Solids (2026),
arXiv:2511.15500 (heat conduction with latent heat, Allen--Cahn freezing, slightly
compressible neo-Hookean elasticity with a thermal/phase-change eigenstrain, AT2 damage)
with its validations. Flat public namespace::

    import ngcryo as nc
    scene = nc.Scene(mesh=..., material=nc.representative_cases(), physics=[...], ...)
    sim = nc.Simulation(scene)
    sim.run()

    case = nc.freezing_scene(mesh, end_time=60.0, convection={"wall": nc.Convection(
        h=1000.0, T_bath=nc.PiecewiseLinear((0.0, 60.0), (273.0, 193.0)))},
        seed={"boundaries": "wall", "thickness": 2e-4})   # a user's own sample
    nc.run_case(case, "results/my_sample")
"""

from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
from importlib.metadata import version as _version

from .errors import BoundsError, ConvergenceError, SimulationError
from .parameters import (DamageParameters, ElasticParameters, FreezingParameters, Material,
                         ThermalParameters, representative_cases, sent_validation,
                         solidification_validation)
from .physics import Field, register_field, unregister_field
from .scene import (PAPER_GROUPS, PHYSICS, Convection, DisplacementBC, Pin, Scene,
                    TimeStepOptions)
from .seed import boundary_distance, seed_layer
from .cases import Case, PiecewiseLinear
from .user_scene import freezing_scene
from .scene_file import load_scene
from .case_runner import run_case
from .simulation import Simulation, StepInfo
from .solvers import NewtonOptions, StaggeredOptions
from .time_integration import StepController, StepPredictor, Substepper

try:  # one source: `version` in pyproject.toml, read from the installed package's metadata
    __version__ = _version("ngcryo")
except _PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "BoundsError", "ConvergenceError", "SimulationError",
    "DamageParameters", "ElasticParameters", "FreezingParameters", "Material",
    "ThermalParameters", "representative_cases", "sent_validation", "solidification_validation",
    "PAPER_GROUPS", "PHYSICS", "Convection", "DisplacementBC", "Pin", "Scene", "TimeStepOptions",
    "Simulation", "StepInfo", "NewtonOptions", "StaggeredOptions",
    "boundary_distance", "seed_layer", "load_scene",
    "Case", "PiecewiseLinear", "freezing_scene", "run_case",
    "Field", "register_field", "unregister_field",
    "StepController", "StepPredictor", "Substepper",
]
