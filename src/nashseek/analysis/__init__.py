"""Analysis of seeking laws: the paper's constants and theorems, and exact stability.

- :func:`game_constants`: ``m``, ``h``, ``l_i`` of Assumptions 2-3.
- :func:`theorem_conditions`, :func:`theorem_gains`: Theorems 1-4, decided exactly.
- :func:`linearize`, :func:`eigenvalues`, :func:`spectral_abscissa`,
  :func:`is_stable`, :func:`convergence_rate`: the closed loop at the Nash
  equilibrium.
- :func:`tune`: gains of fastest local convergence.
- :func:`stability_map`: the spectral abscissa over two gains, with the
  certified region.
- :func:`max_sample_period`: the longest stable period of sampled-data control.
- :func:`max_delay`: the longest stable communication delay of sampled-data control.
- :func:`averaged_extremum_seeking`: the averaged system of extremum seeking, its rate and
  the predicted residual.
"""

from .constants import GameConstants as GameConstants
from .constants import as_quadratic as as_quadratic
from .constants import game_constants as game_constants
from .delay import DelayBound as DelayBound
from .delay import max_delay as max_delay
from .extremum import AveragedExtremumSeeking as AveragedExtremumSeeking
from .extremum import averaged_extremum_seeking as averaged_extremum_seeking
from .linear import Linearization as Linearization
from .linear import Stiffness as Stiffness
from .linear import convergence_rate as convergence_rate
from .linear import eigenvalues as eigenvalues
from .linear import is_stable as is_stable
from .linear import linearize as linearize
from .linear import spectral_abscissa as spectral_abscissa
from .linear import stiffness as stiffness
from .maps import StabilityMap as StabilityMap
from .maps import stability_map as stability_map
from .sampling import SamplePeriodBound as SamplePeriodBound
from .sampling import max_sample_period as max_sample_period
from .theorems import THEOREMS as THEOREMS
from .theorems import TheoremCheck as TheoremCheck
from .theorems import TheoremGains as TheoremGains
from .theorems import theorem_conditions as theorem_conditions
from .theorems import theorem_gains as theorem_gains
from .tuning import TuneResult as TuneResult
from .tuning import tune as tune
