"""Deployment on the board: discretisation, float32 second-order sections, the sampled loop, C99.

Modules, in the order of the export:

- :mod:`validate.deploy.discretise` -- sampling the controller (Tustin, prewarped, or ZOH) and the
  sampled closed loop with the ZOH plant of every load case, with a computation delay.
- :mod:`validate.deploy.sections` -- the discrete controller as float32 second-order sections in
  modal form, with the anti-windup gain.
- :mod:`validate.deploy.float32` -- the rounded sections re-checked (poles, closed loops, frequency
  response) and run with the generated C's arithmetic.
- :mod:`validate.deploy.codegen` -- the C99 code of the section cascade.
- :mod:`validate.deploy.study` -- the sampled-data study on the nonlinear vehicle (the report's
  deployment section).
- :mod:`validate.deploy.pil` -- processor in the loop: that code on the simulated ATmega328P (simavr).
- :mod:`validate.deploy.export` -- :func:`export_controller`, the whole checked export
  (``flywheel-bike export``).

Every public name of these modules is also available here (``validate.deploy.discretize``...).
"""

from validate.deploy import discretise as _discretise, float32 as _float32, sections as _sections
from validate.deploy import study as _study
from validate.deploy.discretise import *  # noqa: F401,F403
from validate.deploy.sections import *  # noqa: F401,F403
from validate.deploy.float32 import *  # noqa: F401,F403
from validate.deploy.study import *  # noqa: F401,F403
from validate.deploy.export import export_controller  # noqa: E402

__all__ = [*_discretise.__all__, *_sections.__all__, *_float32.__all__, *_study.__all__, "export_controller"]
