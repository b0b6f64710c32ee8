"""Analyses of a model or a fit.

``identifiability`` (section II), ``uncertainty`` (parameter covariance and predicted
accuracy), ``metrics`` (the four-point error of section III.E), ``compare`` (changes
against the nominal), ``diagnosis`` (warnings after a fit) and ``holdout`` (a held-out
check).
"""
