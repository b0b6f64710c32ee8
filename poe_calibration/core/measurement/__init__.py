"""What was measured, and how it meets a model.

``samples`` (the sample set), ``noise`` (the measurement noise that whitens eq. (5), and
its estimation), ``sanity`` (unit, frame, joint and quaternion checks before a fit),
``check_targets`` (targets no sample sees), ``frames`` (closed-form measurement and tool
frames, AX = YB) and ``residuals`` (residual statistics).
"""
