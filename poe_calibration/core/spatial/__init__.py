"""SE(3) maths with twists ordered [v; ω], as in the paper (eqs. 1, 2a).

``se3``: exp and log (robust near 0 and π), the Adjoint, the axis of a twist (eq. 44).
"""
