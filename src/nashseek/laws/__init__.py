"""Seeking laws and their parts (gradient information, velocity estimate).

Each named law is described once by a :class:`LawSpec` in its own file;
:data:`LAWS` lists them by name. A spec is callable: ``LAWS["observer"](k1=4,
k2=10, k3=20)`` builds the law.
"""

import importlib as _importlib
import pkgutil as _pkgutil

from ._base import AbstractAffineGradientInformation as AbstractAffineGradientInformation
from ._base import AbstractAffineVelocityEstimate as AbstractAffineVelocityEstimate
from ._base import AbstractGradientInformation as AbstractGradientInformation
from ._base import AbstractLinearGradientInformation as AbstractLinearGradientInformation
from ._base import AbstractPart as AbstractPart
from ._base import AbstractSampledGradientInformation as AbstractSampledGradientInformation
from ._base import AbstractSampledVelocityEstimate as AbstractSampledVelocityEstimate
from ._base import AbstractStructuredVelocityEstimate as AbstractStructuredVelocityEstimate
from ._base import AbstractVelocityEstimate as AbstractVelocityEstimate
from ._binding import AbstractBindingGradientInformation as AbstractBindingGradientInformation
from ._held import COORDINATOR as COORDINATOR
from ._law import SeekingLaw as SeekingLaw
from ._spec import LAWS as LAWS
from ._spec import Constants as Constants
from ._spec import LawSpec as LawSpec
from ._spec import Theorem as Theorem
from ._spec import law_spec as law_spec
from .cluster import ClusterConsensus as ClusterConsensus
from .cluster import distributed_cluster_filter_based as distributed_cluster_filter_based
from .cluster import distributed_cluster_observer_based as distributed_cluster_observer_based
from .constrained import AbstractMultipliers as AbstractMultipliers
from .constrained import MultiplierConsensus as MultiplierConsensus
from .constrained import SharedMultipliers as SharedMultipliers
from .constrained import with_constraints as with_constraints
from .extremum import EXTREMUM_SEEKING as EXTREMUM_SEEKING
from .extremum import EXTREMUM_SEEKING_FILTER as EXTREMUM_SEEKING_FILTER
from .extremum import AveragedDemodulation as AveragedDemodulation
from .extremum import CostNoise as CostNoise
from .extremum import ExtremumSeekingEstimate as ExtremumSeekingEstimate
from .extremum import extremum_seeking as extremum_seeking
from .filter import DISTRIBUTED_FILTER as DISTRIBUTED_FILTER
from .filter import FILTER as FILTER
from .filter import HighPassFilter as HighPassFilter
from .filter import distributed_filter_based as distributed_filter_based
from .filter import filter_based as filter_based
from .gradient import ConsensusEstimate as ConsensusEstimate
from .gradient import FullInformation as FullInformation
from .gradient import MeasuredSelfConsensus as MeasuredSelfConsensus
from .input_map import AbstractInputMap as AbstractInputMap
from .input_map import AbstractModelInputMap as AbstractModelInputMap
from .input_map import ComputedTorque as ComputedTorque
from .input_map import DirectInput as DirectInput
from .input_map import GravityCompensation as GravityCompensation
from .measured import VELOCITY_FEEDBACK as VELOCITY_FEEDBACK
from .measured import MeasuredVelocity as MeasuredVelocity
from .measured import velocity_feedback as velocity_feedback
from .observer import DISTRIBUTED_OBSERVER as DISTRIBUTED_OBSERVER
from .observer import OBSERVER as OBSERVER
from .observer import Observer as Observer
from .observer import distributed_observer_based as distributed_observer_based
from .observer import observer_based as observer_based
from .torque import with_input_map as with_input_map

# every module of this package is imported, so that a law written in a new file registers
# itself (its LawSpec) without any edit here
for _module in _pkgutil.iter_modules(__path__):
    _importlib.import_module(f"{__name__}.{_module.name}")

#: The default gains of every named law (a view of each :class:`LawSpec`).
DEFAULT_GAINS = {name: dict(spec.default_gains) for name, spec in LAWS.items()}


def gains_for(kind, overrides=None, *, name="gains"):
    """The default gains of law ``kind`` updated by ``overrides`` (see :meth:`LawSpec.gains`)."""
    return law_spec(kind).gains(overrides, name=name)


def __getattr__(name):
    # ns.laws.State moved to ns.State (nashseek.core.state) in 0.3.0; the old name works for
    # one release (imported here only when asked for: the core sits above the laws)
    if name == "State":
        import importlib
        import warnings

        warnings.warn(
            "nashseek.laws.State moved to nashseek.State; the old name will be removed in 0.4",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module("nashseek.core.state").State
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
