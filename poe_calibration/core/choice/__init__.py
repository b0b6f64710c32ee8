"""Model choice: which fit the data support, decided by held-out data.

``method_choice`` (method auto), ``selection`` (the compliance term) and ``robust``
(losses and outliers).
"""
