"""poe_calibration: kinematic calibration of serial robots by the POE Adjoint-error method.

Layers (see README, "Architecture"): ``core`` (pure numpy/scipy maths), ``session``
(streams to samples), ``io`` (files, bags, reports), ``ros`` (nodes), ``cli``.
"""

__version__ = "0.1.0"
