"""The calibration: which fit the data support, decided by held-out data.

``identify`` (the orchestrator: duplicates, checks, frames, outliers, compliance terms,
the choice and the final fit), ``options`` (what a user sets, with the defaults of
every front end), ``result`` (the result and the table it was chosen from),
``candidates`` (the models compared), ``heldout`` (the one procedure: a nested test,
then held-out error), ``terms`` (significant compliance terms, free play), ``robust``
(outliers and losses) and ``diagnosis`` (warnings after the fit).
"""
