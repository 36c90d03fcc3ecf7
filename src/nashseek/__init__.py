"""nashseek: Nash equilibrium seeking for second-order players without velocity measurement.

Implements the observer-based, filter-based and distributed seeking laws of
Ye, Yin and Yin, *Nash Equilibrium Seeking for Games in Second-order Systems
without Velocity Measurement* (arXiv:2006.09830), on JAX and diffrax.

Importing nashseek enables JAX's 64-bit mode (``jax_enable_x64``): the laws
and their analysis need double precision.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import analysis as analysis  # noqa: E402
from . import errors as errors  # noqa: E402
from . import games as games  # noqa: E402
from . import laws as laws  # noqa: E402
from . import plotting as plotting  # noqa: E402
from .core.closed_loop import ClosedLoop as ClosedLoop  # noqa: E402
from .core.closed_loop import LinearSplit as LinearSplit  # noqa: E402
from .core.closed_loop import closed_loop as closed_loop  # noqa: E402
from .core.imex import IMEX as IMEX  # noqa: E402
from .core.imex import AbstractLinearSplit as AbstractLinearSplit  # noqa: E402
from .core.options import Save as Save  # noqa: E402
from .core.solve import Outcome as Outcome  # noqa: E402
from .core.solve import Solution as Solution  # noqa: E402
from .core.solve import solve as solve  # noqa: E402
from .core.state import State as State  # noqa: E402
from .domain.cluster import ClusterGame as ClusterGame  # noqa: E402
from .domain.constraints import GNE as GNE  # noqa: E402
from .domain.constraints import LinearConstraints as LinearConstraints  # noqa: E402
from .domain.constraints import (  # noqa: E402
    generalized_nash_equilibrium as generalized_nash_equilibrium,
)
from .domain.equilibrium import nash_equilibrium as nash_equilibrium  # noqa: E402
from .domain.game import AbstractGame as AbstractGame  # noqa: E402
from .domain.game import Game as Game  # noqa: E402
from .domain.game import IndexedGame as IndexedGame  # noqa: E402
from .domain.game import QuadraticGame as QuadraticGame  # noqa: E402
from .domain.graph import Graph as Graph  # noqa: E402
from .domain.topology import AbstractTopology as AbstractTopology  # noqa: E402
from .domain.topology import ConsensusFactors as ConsensusFactors  # noqa: E402
from .domain.topology import GraphOperator as GraphOperator  # noqa: E402
from .domain.values import ValueGame as ValueGame  # noqa: E402
from .edge.batch import BatchResult as BatchResult  # noqa: E402
from .edge.batch import simulate_batch as simulate_batch  # noqa: E402
from .edge.result import SimulationResult as SimulationResult  # noqa: E402
from .edge.simulate import choose_solver as choose_solver  # noqa: E402
from .edge.simulate import simulate as simulate  # noqa: E402
from .laws import LawSpec as LawSpec  # noqa: E402
from .laws import SeekingLaw as SeekingLaw  # noqa: E402
from .laws import distributed_cluster_filter_based as distributed_cluster_filter_based  # noqa: E402
from .laws import (  # noqa: E402
    distributed_cluster_observer_based as distributed_cluster_observer_based,
)
from .laws import distributed_filter_based as distributed_filter_based  # noqa: E402
from .laws import distributed_observer_based as distributed_observer_based  # noqa: E402
from .laws import extremum_seeking as extremum_seeking  # noqa: E402
from .laws import filter_based as filter_based  # noqa: E402
from .laws import observer_based as observer_based  # noqa: E402
from .laws import velocity_feedback as velocity_feedback  # noqa: E402
from .laws import with_constraints as with_constraints  # noqa: E402
from .laws.torque import computed_torque as computed_torque  # noqa: E402
from .laws.torque import passivity_based as passivity_based  # noqa: E402
from .models.actuator import AbstractActuator as AbstractActuator  # noqa: E402
from .models.actuator import ClipSaturation as ClipSaturation  # noqa: E402
from .models.actuator import IdealActuator as IdealActuator  # noqa: E402
from .models.actuator import Saturation as Saturation  # noqa: E402
from .models.actuator import TanhSaturation as TanhSaturation  # noqa: E402
from .models.actuator import saturation as saturation  # noqa: E402
from .models.measurement import AbstractMeasurement as AbstractMeasurement  # noqa: E402
from .models.measurement import ColouredNoise as ColouredNoise  # noqa: E402
from .models.measurement import ExactMeasurement as ExactMeasurement  # noqa: E402
from .models.measurement import MeasurementNoise as MeasurementNoise  # noqa: E402
from .models.measurement import WhiteNoise as WhiteNoise  # noqa: E402
from .models.network import AbstractNetwork as AbstractNetwork  # noqa: E402
from .models.network import AbstractTrigger as AbstractTrigger  # noqa: E402
from .models.network import Communication as Communication  # noqa: E402
from .models.network import EventTrigger as EventTrigger  # noqa: E402
from .models.network import PerfectNetwork as PerfectNetwork  # noqa: E402
from .models.network import Periodic as Periodic  # noqa: E402
from .models.plant import AbstractPlant as AbstractPlant  # noqa: E402
from .models.plant import DoubleIntegrator as DoubleIntegrator  # noqa: E402
from .models.plant import SingleIntegrator as SingleIntegrator  # noqa: E402
from .models.robots import AbstractEulerLagrange as AbstractEulerLagrange  # noqa: E402
from .models.robots import EulerLagrange as EulerLagrange  # noqa: E402
from .models.robots import Pendulum as Pendulum  # noqa: E402
from .models.robots import TwoLinkArm as TwoLinkArm  # noqa: E402
from .models.schedule import GraphSchedule as GraphSchedule  # noqa: E402

__version__ = "0.2.0"
