"""The prior on the errors (MAP fit): its Jacobian rows, its limits, its use.

Truths: central differences of the prior residual along steps of the free basis, the
free fit as the limit of a wide prior, the nominal model as the limit of a tight one,
and a simulated robot close to its nominal where few samples overfit the free fit.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from poe_calibration.core.choice import candidates, heldout
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.fit import bases
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.prior import Prior
from poe_calibration.core.fit.problem import take_step
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_6dof"
NOMINAL = load_model(CONFIG / "nominal.yaml")
STRICT = load_model(CONFIG / "strict.yaml")


def _samples(truth: Model, count: int, seed: int, sigma: float = 0.02) -> Samples:
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, count, rng)
    return Samples(truth.joint_names, theta, measure(truth, theta, sigma, sigma * 0.01, rng))


def _near_nominal(scale: float, seed: int = 0) -> Model:
    """The nominal with every twist and the tool moved by small Adjoint errors (about
    ``scale`` mm and mrad)."""
    rng = np.random.default_rng(seed)
    chain = Chain.from_model(NOMINAL)
    n = chain.n
    eta = rng.normal(0, 1, (n, 6)) * np.r_[np.full(3, scale), np.full(3, scale * 1e-3)]
    tool = rng.normal(0, 1, 6) * np.r_[np.full(3, scale), np.full(3, scale * 1e-3)]
    return NOMINAL.with_chain(chain.updated(eta, tool, np.zeros(n), np.zeros(n), np.zeros(n)))


def test_prior_rows_match_finite_differences() -> None:
    chain = Chain.from_model(STRICT)
    prior = Prior.of(Chain.from_model(NOMINAL), 1.0, 1e-3)
    free = bases.free_basis(chain, np.zeros(6, bool), np.zeros(6, bool)).matrix
    rows = prior.jacobian(chain, free)
    rng = np.random.default_rng(2)
    for _ in range(3):
        x = rng.normal(size=free.shape[1]) * 1e-6
        up = prior.residual(take_step(chain, free, x))
        down = prior.residual(take_step(chain, free, -x))
        np.testing.assert_allclose((down - up) / 2, rows @ x, atol=1e-9, rtol=1e-5)


def test_wide_prior_is_the_free_fit_and_tight_one_the_nominal() -> None:
    truth = _near_nominal(2.0)
    samples = _samples(truth, 30, 4)
    free = fit(NOMINAL, samples)
    wide = fit(NOMINAL, samples, FitSpec(prior=(1e4, 10.0)))
    theta = random_theta(NOMINAL, 50, np.random.default_rng(1))

    def tool(model: Model) -> np.ndarray:
        return Chain.from_model(model).forward(theta)[:, :3, 3]

    np.testing.assert_allclose(tool(wide.model), tool(free.model), atol=1e-4)
    tight = fit(NOMINAL, samples, FitSpec(prior=(1e-6, 1e-9)))
    np.testing.assert_allclose(tool(tight.model), tool(NOMINAL), atol=1e-3)
    twists = np.array([j.twist for j in tight.model.joints])
    assert np.abs(twists - np.array([j.twist for j in NOMINAL.joints])).max() < 1e-3


def test_prior_helps_where_few_samples_overfit() -> None:
    """A robot about 0.5 mm / 0.5 mrad from its nominal, measured at 8 poses by a noisy
    instrument (0.2 mm): the free fit (30 parameters, 48 rows) fits the noise; the prior
    at the tolerance the errors were drawn with does better on poses it never saw, in
    most seeds."""
    better = 0
    for seed in range(6):
        truth = _near_nominal(0.5, seed)
        samples = _samples(truth, 8, 10 + seed, sigma=0.2)
        theta = random_theta(NOMINAL, 200, np.random.default_rng(seed))
        true_p = Chain.from_model(truth).forward(theta)[:, :3, 3]

        def err(model: Model, theta: np.ndarray = theta, true_p: np.ndarray = true_p) -> float:
            p = Chain.from_model(model).forward(theta)[:, :3, 3]
            return float(np.mean(np.linalg.norm(p - true_p, axis=1)))

        fixed = FitSpec(noise="fixed", sigma_position=0.2, sigma_orientation=0.002)
        free = fit(NOMINAL, samples, fixed)
        prior = fit(NOMINAL, samples, replace(fixed, prior=(1.0, 1e-3)))
        better += err(prior.model) < err(free.model)
    assert better >= 5


def test_method_auto_chooses_by_held_out_error() -> None:
    """auto compares the frames, the offsets, three prior scales, constrained and free
    on the same folds (40 poses: 8 equations a free parameter, so the prior is offered)
    and keeps the lowest held-out error among the candidates the nested test supports;
    a nominal without declared relations gets the detected ones, listed."""
    samples = _samples(STRICT, 40, 21)
    result = identify(NOMINAL, samples, Options(compliance="off"))
    choice = result.choice
    assert choice is not None
    assert [r.label for r in choice.rows] == [
        "frames", "offsets", "prior 0.3 mm, 0.3 mrad", "prior 1 mm, 1 mrad",
        "prior 3 mm, 3 mrad", "constrained (declared relations)", "free"]
    eligible = [r for r in choice.rows if r.supported and np.isfinite(r.held_out_chi2)]
    assert choice.chosen == min(eligible, key=lambda r: r.held_out_chi2).label
    assert result.fitted == choice.chosen
    assert result.method == ("constrained" if choice.chosen.startswith("constrained")
                             else "free")
    bare = replace(NOMINAL, constraints=())
    labels = [c.label for c in candidates.geometric(bare, Options(), 0.0)]
    assert labels[5].startswith("constrained (detected: perpendicular joint_1,joint_2")
    assert labels[2:5] == ["prior 0.3 mm, 0.3 mrad", "prior 1 mm, 1 mrad",
                           "prior 3 mm, 3 mrad"]


def test_held_out_rows_do_not_depend_on_where_the_fold_refits_start() -> None:
    """The fold refits start from the fits on every sample: they must give what refits
    from the nominal give, fold by fold (the same minimum of each fold's cost)."""
    samples = _samples(STRICT, 60, 5)
    nominal = replace(NOMINAL, constraints=NOMINAL.constraints)
    table = [c for c in candidates.geometric(nominal, Options(), 60 * 6 / 30)
             if c.label in ("free", "constrained (declared relations)")]
    noise = fit(nominal, samples).noise
    assert noise is not None
    fits = [fit(c.model, samples, replace(c.spec, noise="fixed"), noise=noise.noise)
            for c in table]
    rows = heldout.nested_rows(table, fits, samples, noise.noise)
    rows = [replace(r, supported=True) for r in rows]
    warm = heldout.held_out(table, fits, rows, samples, noise.noise)
    cold = heldout.held_out(table, [replace(f, model=c.model) for f, c in zip(
        fits, table, strict=True)], rows, samples, noise.noise)
    # each refit stops within FOLD_FTOL of its cost's minimum, which leaves the
    # parameters, and the errors of the samples it never saw, within its square root
    tol = np.sqrt(heldout.FOLD_FTOL)
    for w, c in zip(warm, cold, strict=True):
        assert np.isfinite(w.held_out_chi2)
        np.testing.assert_allclose(w.held_out_chi2, c.held_out_chi2, rtol=tol)
        np.testing.assert_allclose(w.held_out_position, c.held_out_position, rtol=tol)


def test_calibrate_defaults_to_auto_and_reports_the_table(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "calibrate",
                          str(CONFIG / "nominal.yaml"), str(CONFIG / "samples_example.csv"),
                          "--json", "--output", str(tmp_path / "r.yaml")], check=True,
                         capture_output=True, text=True).stdout
    data = json.loads(out)
    table = data["model_choice"]["candidates"]
    # 100 poses, 600 equations for 30 parameters: the data outweigh any prior, which is
    # not offered; the geometric robot's compliance terms are dropped
    assert [row["fit"] for row in table] == ["frames", "offsets",
                                             "constrained (declared relations)", "free"]
    eligible = [r for r in table if r["supported"] and r["held_out_chi2_per_row"]]
    best = min(eligible, key=lambda row: row["held_out_chi2_per_row"])
    assert data["model_choice"]["chosen"] == best["fit"] == data["fitted"]
    section = load_model(tmp_path / "r.yaml").extra["calibration"]
    assert section["model_choice"]["chosen"] == best["fit"]  # type: ignore[index]
    assert section["fitted"] == best["fit"]  # type: ignore[index]
