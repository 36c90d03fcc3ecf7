"""Seeking laws and their parts (gradient information, velocity estimate)."""

from ._base import GradientInformation as GradientInformation
from ._base import SeekingLaw as SeekingLaw
from ._base import State as State
from ._base import VelocityEstimate as VelocityEstimate
from .defaults import DEFAULT_GAINS as DEFAULT_GAINS
from .defaults import gains_for as gains_for
from .filter import HighPassFilter as HighPassFilter
from .filter import distributed_filter_based as distributed_filter_based
from .filter import filter_based as filter_based
from .gradient import ConsensusEstimate as ConsensusEstimate
from .gradient import FullInformation as FullInformation
from .measured import MeasuredVelocity as MeasuredVelocity
from .measured import velocity_feedback as velocity_feedback
from .observer import Observer as Observer
from .observer import distributed_observer_based as distributed_observer_based
from .observer import observer_based as observer_based

#: The constructors of the named laws, keyed by ``SeekingLaw.kind``.
LAWS = {
    "observer": observer_based,
    "filter": filter_based,
    "distributed_observer": distributed_observer_based,
    "distributed_filter": distributed_filter_based,
    "velocity_feedback": velocity_feedback,
}
