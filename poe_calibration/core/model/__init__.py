"""The POE model and what it implies.

``model`` (joints, tool, targets, ratios, screw pitch: eqs. 1, 33, 44-46),
``kinematics`` (the forward kinematics ``Chain``), ``compliance`` (the joint compliance
term under gravity), ``constraints`` (joint relations, section III), ``detect`` (the
relations a nominal satisfies) and ``dh`` (DH / modified-DH tables ↔ POE models).
"""
