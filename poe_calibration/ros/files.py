"""Which files a network peer may have the node read: the ``poses_file`` of a
``~/run_plan`` goal.

Any peer on the DDS domain can send a goal, and the node opens what it names with its
own rights; so a goal may name only a file whose real location (every link followed)
lies inside one of these folders:

- the share folder of a package, as ``package://<package>/<path>`` (the ament index; a
  plain path or ``file://`` URL may name a file of ``poe_calibration``'s own share);
- the session folder (the sample log's);
- ``plan_folder``, a read-only parameter the operator sets (empty: none).

A name with a ``..`` component is refused outright, and so is a file reached through a
link that leads out of those folders. A share folder's own links are part of its
package: ``make setup`` and ``colcon build --symlink-install`` lay share folders out as
links into the package's source, and what they point at counts as inside
(:meth:`Folders.of_share`). Only a regular file of at most :data:`MAX_BYTES` is read.

A refusal (:class:`FileRefused`) names the goal's field and the rule, never anything
read from a file; what a goal-named file holds is never echoed either
(:func:`read_goal_plan`).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from poe_calibration.errors import PoeCalibrationError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from poe_calibration.core.model.model import Model

PACKAGE_URL = "package://"
FILE_URL = "file://"
OWN_PACKAGE = "poe_calibration"
MAX_NAME = 1024  # characters of a name a goal may give
MAX_BYTES = 64 * 1024 * 1024  # a POSES.csv of a million poses is far smaller
MAX_LINKS = 10_000  # entries of a share folder looked at for its install links
SHOWN = 80  # characters of a refused name quoted back (it is the peer's own text)


class FileRefused(PoeCalibrationError):
    """A file a peer named that the node will not read (or could not use)."""


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


@dataclass(frozen=True)
class Folders:
    """Real folders (and files) a peer-named file may be in."""

    real: tuple[str, ...]

    @classmethod
    def of(cls, folders: Iterable[Path]) -> Folders:
        """The real paths of ``folders`` (each link resolved)."""
        return cls(tuple(os.path.realpath(f) for f in folders))

    @classmethod
    def of_share(cls, share: Path) -> Folders:
        """A package's share folder and the targets of the links inside it (its install
        layout: a development install links into the package's source)."""
        real = [os.path.realpath(share)]
        seen = 0
        for top, dirs, files in os.walk(share):
            for name in (*dirs, *files):
                seen += 1
                entry = os.path.join(top, name)
                if os.path.islink(entry):
                    real.append(os.path.realpath(entry))
            if seen > MAX_LINKS:
                break
        return cls(tuple(real))

    def holds(self, real_path: str) -> bool:
        return any(_inside(real_path, folder) for folder in self.real)


class GoalFiles:
    """Resolves and checks the files goals name, for one node.

    Args:
        session: the session folder.
        plan_folder: the operator's folder of plans (None: none).
    """

    def __init__(self, session: Path, plan_folder: Path | None) -> None:
        self._plain = [session] + ([plan_folder] if plan_folder is not None else [])
        self._shares: dict[str, Folders] = {}
        self._described = ", ".join(
            [f"package://<package>/<file>, the session folder {session}"]
            + ([f"plan_folder {plan_folder}"] if plan_folder is not None
               else ["plan_folder (unset)"]))

    def _share(self, package: str, field: str, value: str) -> tuple[Path, Folders]:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            share = Path(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError, LookupError):
            raise self._refuse(field, value, "no such package is installed") from None
        if package not in self._shares:
            self._shares[package] = Folders.of_share(share)
        return share, self._shares[package]

    def _own_share(self) -> tuple[str, ...]:
        """poe_calibration's share folder with its install links (none when the package
        is not in the ament index: run from a source tree)."""
        try:
            return self._share(OWN_PACKAGE, "", "")[1].real
        except FileRefused:
            return ()

    def resolve(self, value: str, field: str) -> Path:
        """The real path of the regular file ``value`` names (a path, ``file://`` URL or
        ``package://`` URL), checked against the folders above.

        Raises:
            FileRefused: anything else, naming ``field`` and the rule.
        """
        if len(value) > MAX_NAME or "\0" in value:
            raise self._refuse(field, value, f"not a file name (at most {MAX_NAME} "
                               "characters, no NUL)")
        if value.startswith(PACKAGE_URL):
            package, _, inside = value[len(PACKAGE_URL):].partition("/")
            if not package or not inside or ".." in Path(inside).parts:
                raise self._refuse(field, value, "not package://<package>/<file> without "
                                   "'..'")
            share, allowed = self._share(package, field, value)
            candidate = share / inside
        else:
            path = Path(value.removeprefix(FILE_URL))
            if ".." in path.parts:
                raise self._refuse(field, value, "'..' is not allowed")
            candidate = path if path.is_absolute() else Path.cwd() / path
            allowed = Folders(Folders.of(self._plain).real + self._own_share())
        real = os.path.realpath(candidate)
        if not allowed.holds(real):
            raise self._refuse(field, value, "outside the folders a goal may name")
        try:
            info = os.stat(real)
        except OSError:
            raise self._refuse(field, value, "no such file") from None
        if not stat.S_ISREG(info.st_mode):
            raise self._refuse(field, value, "not a regular file")
        if info.st_size > MAX_BYTES:
            raise self._refuse(field, value, f"larger than {MAX_BYTES >> 20} MiB")
        return Path(real)

    def _refuse(self, field: str, value: str, why: str) -> FileRefused:
        shown = value if len(value) <= SHOWN else value[:SHOWN] + "..."
        return FileRefused(f"goal field '{field}' ({shown!r}) refused: {why}; a goal may "
                           f"name a file (no '..', no link leading out) in: "
                           f"{self._described}")


def read_goal_plan(path: Path, field: str, model: Model) -> NDArray[np.float64]:
    """The poses (m, n; model units) of the POSES.csv ``path`` (resolved by
    :meth:`GoalFiles.resolve`, or the operator's ``planned_poses``) for a goal's answer:
    a file that is no POSES.csv of the model's joints is refused without a word of what
    it holds."""
    from poe_calibration.io.poses_csv import read_poses_csv

    try:
        return read_poses_csv(path, model.joint_names)
    except (PoeCalibrationError, ValueError, OSError):  # ValueError: not UTF-8 text
        raise FileRefused(f"{field}: the file is not a POSES.csv of this model (a header "
                          f"naming the joints {', '.join(model.joint_names)}, then one "
                          "row of numbers per pose)") from None
