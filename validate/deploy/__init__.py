"""Deployment on the board: discretisation, float32 second-order sections, the sampled loop, C99.

Modules:

- :mod:`validate.deploy.study` -- discretisation, the sampled closed loop with the ZOH plant, float32
  sections, the sampled nonlinear study.
- :mod:`validate.deploy.codegen` -- the C99 code of a float32 section cascade.
- :mod:`validate.deploy.pil` -- processor in the loop: that code on the simulated ATmega328P (simavr).
"""

from validate.deploy.study import *  # noqa: F401,F403
from validate.deploy.study import __all__  # noqa: F401
