"""poe_calibration itself, run the same way as the peers (our venv)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import common

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Joint, Model
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[3]


def main() -> None:
    d, repeats = common.arguments()
    if str(d.get("kind", "synthetic")) == "real":  # gen_real.py: nominal DH + our frames, mm
        lo, hi = d["limits"]
        model = Model(str(d["robot"]), tuple(
            Joint(str(name), "revolute", tw.copy(), limits=(float(a), float(b)))
            for name, tw, a, b in zip(d["joint_names"], d["nominal_twists"], lo, hi,
                                      strict=True)), d["nominal_tool"].copy(), length_unit="mm")
    else:
        model = load_model(ROOT / "config" / str(d["robot"]) / "nominal.yaml")
    fk_err = common.check_nominal(Chain.from_model(model).forward(d["check_theta"]),
                                  d["check_poses"], "ours")
    samples = Samples(tuple(model.joint_names), d["theta"], d["poses"])
    # whitened with the data file's sigma, as FIGAROH is (noise="fixed": not estimated)
    opts = FitSpec(method="free", weighting="whiten", sigma_position=float(d["sigma_p"]),
                   sigma_orientation=float(d["sigma_o"]), noise="fixed")
    res, med, times = common.timed(lambda: fit(model, samples, opts), repeats)
    g_cal = Chain.from_model(res.model).forward(d["verify_theta"])
    common.emit({"tool": "ours", "robot": str(d["robot"]), "seed": int(d["seed"]),
                 "n": int(d["n"]), "nominal_fk_err": fk_err, "iterations": res.iterations,
                 "converged": bool(res.converged), "identify_s": med, "identify_all_s": times,
                 **common.accuracy(d["verify_poses"], g_cal)})


if __name__ == "__main__":
    main()
