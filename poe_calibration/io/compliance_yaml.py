"""The ``compliance`` section of MODEL.yaml / RESULT.yaml (``core.model.compliance``).

Self-contained, so that any reader can reproduce the predictions::

    compliance:
      mode: auto                  # auto | off | on: what calibrate, replay and the node do
      source: geometry            # geometry (unit point masses) | masses (kg)
      gravity: [0, 0, -1]         # unit direction in the measurement frame
      masses:                     # point masses: the last joint that moves each, its
        - {name: wrist, link: joint_6, position: [800, 0, 1170], mass: 1.0}
                                  # zero-configuration position (measurement frame,
                                  # model length unit) and mass (kg; 1 for geometry)
      payload: {mass: 2.0, position: [0, 0, 50]}   # optional, tool frame (masses only)
      terms:                      # written by a fit; read back as they are
        - {joint: joint_2, masses: [wrist], coefficient: 1.8e-4, sigma: 2.7e-5}
      coefficient_unit: rad/m     # rad/(N m) for masses: stiffness K = 1/coefficient
      reference_twists: [[...]]   # the nominal twists the torques are evaluated with

The deflected joints are θ_eff,i = θ_i + Σ coefficient · τ, τ the gravity torque of a
term's masses about joint i's axis in the chain of ``reference_twists`` (metres; N·m
with the standard gravity for masses). A model file may give only ``mode``, or
``gravity`` and ``masses``/``payload``: the fit then places the terms.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from poe_calibration.core.errors import ConfigError, ModelError
from poe_calibration.core.model import compliance as cm
from poe_calibration.core.model.model import Model

_KEYS = {"mode", "source", "gravity", "masses", "payload", "terms", "coefficient_unit",
         "stiffness_unit",
         "reference_twists", "note", "selection"}


def _fail(source: str, field: str, message: str) -> ModelError:
    return ModelError(f"field compliance.{field}: {message}", source=source)


def _vector(source: str, value: Any, field: str, size: int) -> np.ndarray:
    try:
        out = np.array([float(x) for x in value])
    except (TypeError, ValueError) as err:
        raise _fail(source, field, f"expected {size} numbers, got {value!r}") from err
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise _fail(source, field, f"expected {size} finite numbers, got {value!r}")
    return out


def _masses(raw: Any, model: Model, source: str) -> list[cm.PointMass]:
    if not isinstance(raw, list):
        raise _fail(source, "masses", "expected a list of {name, link, position, mass}")
    out = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict):
            raise _fail(source, f"masses[{i}]", "expected {name, link, position, mass}")
        link = item.get("link")
        if link not in model.joint_names:
            raise _fail(source, f"masses[{i}].link", f"expected the name of the last joint "
                        f"that moves the mass, one of {', '.join(model.joint_names)}; got "
                        f"{link!r}")
        mass = item.get("mass", 1.0)
        if isinstance(mass, bool) or not isinstance(mass, int | float) or not mass > 0:
            raise _fail(source, f"masses[{i}].mass", f"expected a positive number (kg), got "
                        f"{mass!r}")
        out.append(cm.PointMass(str(item.get("name", f"mass_{i}")),
                                model.joint_names.index(link),
                                _vector(source, item.get("position"),
                                        f"masses[{i}].position", 3), float(mass)))
    return out


def _payload(raw: Any, model: Model, source: str) -> cm.PointMass | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise _fail(source, "payload", "expected {mass, position} (tool frame)")
    mass = raw.get("mass")
    if isinstance(mass, bool) or not isinstance(mass, int | float) or not mass > 0:
        raise _fail(source, "payload.mass", f"expected a positive number (kg), got {mass!r}")
    local = _vector(source, raw.get("position", [0, 0, 0]), "payload.position", 3)
    zero = model.tool[:3, :3] @ local + model.tool[:3, 3]
    return cm.PointMass("payload", model.n - 1, zero, float(mass))


def read_compliance(raw: Any, model: Model, source: str) -> Model:
    """``model`` with the term and mode of a ``compliance`` section (None: unchanged)."""
    from dataclasses import replace

    if raw is None:
        return model
    if not isinstance(raw, dict):
        raise _fail(source, "(section)", "expected a mapping")
    unknown = set(raw) - _KEYS
    if unknown:
        raise _fail(source, "(section)", f"unknown keys {sorted(unknown)}; expected "
                    f"{sorted(_KEYS)}")
    mode = raw.get("mode")
    if mode is not None and mode not in cm.MODES:
        raise _fail(source, "mode", f"expected one of {', '.join(cm.MODES)}, got {mode!r}")
    try:
        gravity = cm.unit_gravity(None if raw.get("gravity") is None else
                                  _vector(source, raw["gravity"], "gravity", 3))
    except ConfigError as err:
        raise _fail(source, "gravity", str(err)) from err
    comp = _term(raw, model, gravity, source)
    return replace(model, compliance=comp, compliance_mode=mode)


def _term(raw: dict[str, Any], model: Model, gravity: np.ndarray,
          source: str) -> cm.Compliance | None:
    masses = _masses(raw.get("masses", []), model, source)
    payload = _payload(raw.get("payload"), model, source)
    kind = raw.get("source", "masses" if masses or payload else "geometry")
    if kind not in cm.SOURCES:
        raise _fail(source, "source", f"expected one of {', '.join(cm.SOURCES)}, got {kind!r}")
    terms = raw.get("terms")
    if terms is None:
        if kind == "masses":
            return cm.from_masses(model, masses, payload, gravity)
        return None if not raw.get("gravity") else cm.from_geometry(model, gravity)
    allm = tuple(masses) + ((payload,) if payload else ())
    names = [m.name for m in allm]
    parsed, beta, sigma = [], [], []
    for i, t in enumerate(terms if isinstance(terms, list) else [None]):
        if not isinstance(t, dict) or t.get("joint") not in model.joint_names or any(
                m not in names for m in t.get("masses", [None])):
            raise _fail(source, f"terms[{i}]", f"expected {{joint, masses, coefficient}} with a "
                        f"joint of the model and masses from {names}, got {t!r}")
        parsed.append(cm.Term(model.joint_names.index(t["joint"]),
                              tuple(names.index(m) for m in t["masses"])))
        beta.append(float(t.get("coefficient", 0.0)))
        sigma.append(float("nan") if t.get("sigma") is None else float(t["sigma"]))
    ref = raw.get("reference_twists")
    reference = (np.array([j.twist for j in model.joints], dtype=float) if ref is None else
                 np.array(ref, dtype=float))
    if reference.shape != (model.n, 6):
        raise _fail(source, "reference_twists", f"expected {model.n} twists of 6 numbers")
    return cm.Compliance(source=kind, gravity=gravity, masses=allm, terms=tuple(parsed),
                         reference=reference,
                         ratios=np.array([j.ratio for j in model.joints], dtype=float),
                         metres_per_unit=model.metres_per_unit,
                         coefficients=np.array(beta),
                         sigma=None if all(np.isnan(sigma)) else np.array(sigma))


def fitted(comp: cm.Compliance | None) -> bool:
    """Whether a compliance term was fitted (a coefficient or a sigma), not only placed
    from the masses a URDF or a model file gives, with zero coefficients."""
    return comp is not None and (bool(np.any(comp.coefficients != 0))
                                 or comp.sigma is not None)


def compliance_to_dict(model: Model) -> dict[str, Any] | None:
    """The section of ``model`` (None when it has neither a term nor a mode). A term no
    fit placed (zero coefficients: a URDF's link masses) is written as its masses and
    gravity only, which place the same term when read back."""
    comp = model.compliance
    if comp is None:
        return None if model.compliance_mode is None else {"mode": model.compliance_mode}
    names = model.joint_names
    out: dict[str, Any] = {} if model.compliance_mode is None else {
        "mode": model.compliance_mode}
    out |= {"source": comp.source, "gravity": [float(x) for x in comp.gravity],
            "masses": [{"name": m.name, "link": names[m.link],
                        "position": [float(x) for x in m.position], "mass": float(m.mass)}
                       for m in comp.masses]}
    if not fitted(comp):
        return out
    out |= {"terms": [{"joint": names[t.joint], "masses": [comp.masses[i].name for i in t.masses],
                       "coefficient": float(comp.coefficients[k]),
                       "sigma": None if comp.sigma is None else float(comp.sigma[k])}
                      for k, t in enumerate(comp.terms)],
            "coefficient_unit": comp.unit,
            "reference_twists": [[float(x) for x in tw] for tw in comp.reference],
            "note": ("theta_eff = theta + sum over terms of coefficient * gravity torque of "
                     "the term's masses about its joint's axis, in the chain of "
                     "reference_twists at the measured joints (lever arms in m; masses "
                     "in kg times 9.80665 m/s^2 for source masses)")}
    if comp.source == "masses":
        with np.errstate(divide="ignore"):
            low, high = comp.stiffness_interval()
            for item, k, lo, hi in zip(out["terms"], comp.stiffness(), low, high, strict=True):
                item["stiffness"] = float(k) if np.isfinite(k) else None
                if np.isfinite(lo):  # 95 %: β ± 1.96σ, inverted (K = 1/β)
                    item["stiffness_interval_95"] = [float(lo),
                                                     float(hi) if np.isfinite(hi) else None]
        out["stiffness_unit"] = "N m/rad"
    return out


__all__ = ["compliance_to_dict", "fitted", "read_compliance"]
