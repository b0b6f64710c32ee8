"""Build the interface packages poe_calibration needs where the environment lacks them.

Each folder beside this script (``control_msgs/``, ``tf2_msgs/``) holds the few
interfaces of that package the nodes use, written from the package's published field
lists: the same package, type, field and constant names and types, so the RIHS01 type
hash equals that of the distribution's own package and a real controller or RViz talks
to the nodes unchanged. The folders hold no ``package.xml`` and no ``CMakeLists.txt``
on purpose: colcon, rosdep and a ROS install never see them beside the real packages.

``make setup`` runs this after the real ``ros2`` tools (whose installer builds the real
packages). For each folder named, when the venv's interpreter can import its types it
says where they come from and builds nothing. Otherwise it writes ``package.xml`` and
``CMakeLists.txt`` into ``BUILD_DIR/fallback/<pkg>/``, builds the package with rosidl
and installs it into the venv prefix, with a marker file
``share/<pkg>/poe_calibration_fallback`` holding the definitions' digest: a package
built here is rebuilt when its definitions change, and never replaces another.

    build.py --venv .venv --build-dir build --cmake cmake --generator Ninja PKG...
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
MARKER = "poe_calibration_fallback"
KINDS = ("msg", "srv", "action")
# a field's type naming another package: pkg/Type or pkg/msg/Type (arrays, bounds too)
PACKAGE_TYPE = re.compile(r"^\s*([a-z][a-z0-9_]*)/(?:msg/)?[A-Z]\w*", re.MULTILINE)
# the wheels' imported targets name the wheel build machine's include folders
# (/opt/python/...): the filter of msg_defs/poe_calibration_msgs/CMakeLists.txt
WHEEL_INCLUDE_FILTER = """\
get_property(imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(target ${imported})
  if(target MATCHES "__rosidl_generator_py$")
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs)
      list(FILTER dirs EXCLUDE REGEX "^/opt/python/")
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${dirs}")
    endif()
  endif()
endforeach()
"""


class BuildError(Exception):
    """A step of the build failed; the message says which and where its log is."""


def definitions(package: str) -> list[Path]:
    """The interface files of ``package`` here, relative to its folder (msg/X.msg ...)."""
    root = HERE / package
    files = sorted(p.relative_to(root) for kind in KINDS for p in (root / kind).glob(f"*.{kind}"))
    if not files:
        raise BuildError(f"{root}: no interface definitions (expected msg/*.msg, action/*.action)")
    return files


def dependencies(package: str, files: list[Path]) -> list[str]:
    """The packages the definitions name in their fields (action_msgs for actions)."""
    found = {m for f in files for m in PACKAGE_TYPE.findall((HERE / package / f).read_text())}
    if any(f.suffix == ".action" for f in files):
        found.add("action_msgs")
    return sorted(found - {package})


def digest(package: str, files: list[Path]) -> str:
    """sha256 over the definitions' paths and text: what the marker file records."""
    h = hashlib.sha256()
    for f in files:
        h.update(f"{f}\n".encode())
        h.update((HERE / package / f).read_bytes())
    return h.hexdigest()


def import_check(package: str, files: list[Path]) -> str:
    """Python that imports every type of ``files`` from ``package``."""
    by_kind: dict[str, list[str]] = {}
    for f in files:
        by_kind.setdefault(f.parent.name, []).append(f.stem)
    return "; ".join(f"from {package}.{kind} import {', '.join(names)}"
                     for kind, names in sorted(by_kind.items()))


def importable(python: Path, venv: Path, code: str) -> tuple[bool, str]:
    """(whether ``code`` runs in a fresh ``python``, its last error line)."""
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv))
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    run = subprocess.run([str(python), "-c", code], env=env, capture_output=True, text=True,
                         check=False)
    lines = run.stderr.strip().splitlines()
    return run.returncode == 0, lines[-1] if lines else ""


def package_xml(package: str, deps: list[str]) -> str:
    depends = "".join(f"  <depend>{d}</depend>\n" for d in deps)
    return f"""<?xml version="1.0"?>
<package format="3">
  <name>{package}</name>
  <version>0.0.0</version>
  <description>The interfaces of {package} that poe_calibration uses, built by its make
    setup where {package} is not installed (the same type hashes as the real package).
  </description>
  <maintainer email="maintainer@example.com">poe_calibration maintainers</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
{depends}  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""


def cmakelists(package: str, files: list[Path], deps: list[str]) -> str:
    finds = "".join(f"find_package({d} REQUIRED)\n" for d in deps)
    listed = "".join(f'  "{f.as_posix()}"\n' for f in files)
    return f"""cmake_minimum_required(VERSION 3.21)
project({package})
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
{finds}rosidl_generate_interfaces(${{PROJECT_NAME}}
{listed}  DEPENDENCIES {' '.join(deps)}
)
{WHEEL_INCLUDE_FILTER}install(FILES {MARKER} DESTINATION share/${{PROJECT_NAME}})
ament_export_dependencies(rosidl_default_runtime)
ament_package()
"""


def source_tree(package: str, files: list[Path], out: Path, sha: str) -> Path:
    """``out/fallback/<package>``: the definitions, package.xml and CMakeLists.txt."""
    top = out / "fallback"
    src = top / package
    shutil.rmtree(src, ignore_errors=True)
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(HERE / package / f, src / f)
    deps = dependencies(package, files)
    (src / "package.xml").write_text(package_xml(package, deps))
    (src / "CMakeLists.txt").write_text(cmakelists(package, files, deps))
    (src / MARKER).write_text(f"{sha}\n")
    for name in ("COLCON_IGNORE", "AMENT_IGNORE", "CATKIN_IGNORE"):  # never a workspace
        (top / name).touch()
    return src


def run_logged(cmd: list[str], log: Path, what: str) -> None:
    with open(log, "w") as out:
        done = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, check=False)
    if done.returncode:
        tail = log.read_text(errors="replace").splitlines()[-30:]
        raise BuildError("\n".join([*tail, f"{what} failed (exit {done.returncode}); "
                                           f"the whole log: {log}"]))


def build(package: str, args: argparse.Namespace) -> None:
    files = definitions(package)
    sha = digest(package, files)
    marker = args.venv / "share" / package / MARKER
    ours = marker.is_file()
    if ours and marker.read_text().strip() == sha:
        print(f"== setup: {package}: the fallback built from {HERE / package} is installed")
        return
    if not ours:
        ok, error = importable(args.python, args.venv, import_check(package, files))
        if ok:
            print(f"== setup: {package}: installed, not built here")
            return
        print(f"== setup: {package} cannot be imported ({error}): building its "
              f"interfaces from {HERE / package} into {args.venv}")
    else:
        print(f"== setup: {package}: the definitions in {HERE / package} changed: rebuilding")
    src = source_tree(package, files, args.build_dir, sha)
    work = args.build_dir / "fallback" / f"{package}-build"
    shutil.rmtree(work, ignore_errors=True)
    logs = args.build_dir / "fallback"
    run_logged([args.cmake, "-S", str(src), "-B", str(work), "-G", args.generator,
                "-DCMAKE_BUILD_TYPE=Release", "-DBUILD_TESTING=OFF",
                f"-DCMAKE_PREFIX_PATH={args.venv}", f"-DCMAKE_INSTALL_PREFIX={args.venv}",
                f"-DPython3_EXECUTABLE={args.python}"],
               logs / f"{package}.configure.log", f"configuring {package}")
    run_logged([args.cmake, "--build", str(work), "-j", str(args.jobs)],
               logs / f"{package}.build.log", f"building {package}")
    run_logged([args.cmake, "--install", str(work)], logs / f"{package}.install.log",
               f"installing {package}")
    ok, error = importable(args.python, args.venv, import_check(package, files))
    if not ok:
        raise BuildError(f"{package} was installed into {args.venv} but its types still "
                         f"cannot be imported: {error}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--venv", type=Path, required=True, help="the venv (install prefix)")
    parser.add_argument("--build-dir", type=Path, required=True,
                        help="where the generated packages, their builds and logs go")
    parser.add_argument("--cmake", default="cmake", help="the cmake executable")
    parser.add_argument("--generator", default="Unix Makefiles", help="CMake generator")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("packages", nargs="+", help="folders beside this script")
    args = parser.parse_args(argv)
    args.venv = args.venv.resolve()
    args.build_dir = args.build_dir.resolve()
    args.python = args.venv / "bin" / "python"
    os.environ["AMENT_PREFIX_PATH"] = str(args.venv)  # rosidl finds its generators there
    (args.build_dir / "fallback").mkdir(parents=True, exist_ok=True)
    try:
        for package in args.packages:
            build(package, args)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
