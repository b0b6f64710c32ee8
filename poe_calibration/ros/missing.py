"""A clear error for a ROS interface package the environment lacks.

control_msgs (FollowJointTrajectory: ``~/run_plan``, ``sim_robot``'s trajectory motion)
and tf2_msgs (``/tf_static``) are run-time dependencies of the package (package.xml)
that a ROS install has and the Jazzy pip wheels lack (``make setup`` builds them where
they are missing). The modules that need one import it inside ``try`` and raise
:func:`missing_interface`'s error, so a missing package reads as which package and
how to get it, never as a traceback from an unrelated import.
"""

from __future__ import annotations


class MissingInterfaceError(ImportError):
    """A ROS interface package that a feature needs cannot be imported."""


def missing_interface(package: str, cause: ImportError) -> MissingInterfaceError:
    """The error saying that ``package`` is missing and how to install it (the caller
    says what goes without it)."""
    apt = "ros-jazzy-" + package.replace("_", "-")
    return MissingInterfaceError(
        f"the ROS interface package {package} cannot be imported ({cause}): on ROS 2 Jazzy "
        f"`apt install {apt}` (or rosdep install); in this repository's venv `make setup` "
        "builds it", name=package)
