"""Regenerate the bundled bags: simulated calibration sessions of the paper's robots
(what a session is: test/session_bags.py, shared with the tests and the replay
benchmark). Run from the repository root::

    .venv/bin/python bags/make_bags.py            # rewrites bags/paper_*_session
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for folder in (ROOT, ROOT / "test"):  # run as a script from a checkout
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from session_bags import BUNDLED, duration, write_bag  # noqa: E402

from poe_calibration.io.model_yaml import load_model  # noqa: E402


def main() -> int:
    """Rewrite every bundled bag."""
    for name, (model_file, spec) in BUNDLED.items():
        out = HERE / name
        if out.exists():
            shutil.rmtree(out)
        count = write_bag(out, load_model(ROOT / model_file), spec)
        size = sum(f.stat().st_size for f in out.iterdir())
        print(f"{out.relative_to(ROOT)}: {count} messages, {duration(spec):.0f} s, "
              f"{size / 1e6:.2f} MB (truth {model_file})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
