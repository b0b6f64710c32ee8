"""One fit of one fully specified model.

``jacobian`` (the calibration Jacobian from Adjoint maps, eqs. 2-5, 8, 35), ``bases``
(free and composed error bases, eqs. 17, 25-32, 47), ``problem`` (the whitened
residual), ``solver`` (Levenberg-Marquardt), ``prior`` (the MAP fit), ``retraction``
(the relations restored after a constrained step), ``spec`` (what a fit is asked and
gives back) and ``fit``.
"""
