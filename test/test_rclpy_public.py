"""The package uses rclpy's public API only: no private attribute of an rclpy object.

Two independent lists of what is private: names a reviewer named as rclpy internals
(entity handles and their take calls, the parameter overrides, the executor's callback
group protocol, the C extension), and every ``_name`` attribute a real rclpy node, its
entities and its executors carry (collected from live objects, so a new rclpy version's
internals are covered too). The package's sources are scanned for ``._name`` accesses
and those names. One module is exempt: :data:`ADAPTER`, ``poe_calibration/ros/pump.py``,
where the stream pump takes messages past the executor because no supported executor
keeps up within 1.5x of its CPU (``benchmarks/NODE.md``), and only on the rclpy versions
it checks.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import String
from std_srvs.srv import Trigger

PACKAGE = Path(__file__).resolve().parents[1] / "poe_calibration"
# Internals by name: the entity handle and its take calls, the overrides, the callback
# group protocol an executor calls, the C extension behind rclpy.
NAMED = ("handle", "take_message", "service_take_request", "_parameter_overrides",
         "can_execute", "beginning_execution", "ending_execution", "rclpy_implementation",
         "_rclpy_pybind11", "rclpy.impl")
ADAPTER = PACKAGE / "ros" / "pump.py"  # the single allowed place
ATTRIBUTE = re.compile(r"(?<!\bself)(?<!\bcls)\.(_[a-z]\w*)\b")  # on another object
OWN = re.compile(r"\bself\.(_[a-z]\w*)\b")


def _named_hits(text: str) -> list[str]:
    return [name for name in NAMED
            if re.search(rf"(?<![\w]){re.escape(name)}\b" if name.startswith("_")
                         else rf"\.{re.escape(name)}\b|\b{re.escape(name)}\(", text)]


def rclpy_private_names() -> tuple[set[str], set[str]]:
    """Every ``_name`` (not dunder) of live rclpy objects and their classes: those of
    a node, and those of all (node, entities, executors)."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=0)
    names: set[str] = set()
    try:
        node = rclpy.create_node("private_names", context=context, start_parameter_services=True)
        node_names = set(dir(node)) | set(vars(node))
        objects: list[object] = [
            node.create_subscription(String, "t", lambda _: None, 1),
            node.create_publisher(String, "t", 1),
            node.create_service(Trigger, "s", lambda q, r: r),
            node.create_client(Trigger, "s"), node.create_timer(1.0, lambda: None),
            SingleThreadedExecutor(context=context), MultiThreadedExecutor(context=context)]
        classes = (Node, Subscription, Publisher, Service, Client, Timer, Executor,
                   CallbackGroup)
        for item in (*objects, *classes):
            names.update(dir(item))
            names.update(getattr(item, "__dict__", {}))
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)

    def private(found: set[str]) -> set[str]:
        return {n for n in found if n.startswith("_") and not n.startswith("__")}

    return private(node_names), private(names | node_names)


def sources() -> Iterator[tuple[Path, str]]:
    """Every module of the package but the adapter."""
    for path in sorted(PACKAGE.rglob("*.py")):
        if path != ADAPTER:
            yield path, path.read_text()


def test_the_adapter_is_the_one_place_and_checks_the_version() -> None:
    """The exemption names a module that exists, does use the internals, and gates
    them on rclpy's version."""
    text = ADAPTER.read_text()
    assert {"handle", "take_message"} <= set(_named_hits(text))
    assert "TESTED_RCLPY" in text and "if not POLLING" in text


@pytest.fixture(scope="module")
def private() -> set[str]:
    return rclpy_private_names()[1]


@pytest.fixture(scope="module")
def node_private() -> set[str]:
    return rclpy_private_names()[0]


def test_the_scan_finds_private_use(private: set[str]) -> None:
    """A scan that cannot fail is no check: it must see the code it forbids."""
    assert "_parameter_overrides" in private and "_parameters" in private
    assert "_parameter_overrides" in rclpy_private_names()[0]
    bad = ("given = node._parameter_overrides\n"
           "with sub.handle:\n    sub.handle.take_message(sub.msg_type, False)\n")
    assert set(_named_hits(bad)) == {"_parameter_overrides", "handle", "take_message"}
    assert set(ATTRIBUTE.findall(bad)) & private == {"_parameter_overrides"}


def test_no_rclpy_internals_by_name() -> None:
    hits = {str(path.relative_to(PACKAGE.parent)): found for path, text in sources()
            if (found := _named_hits(text))}
    assert not hits, f"rclpy internals used: {hits}"


def test_no_private_attribute_of_an_rclpy_object(private: set[str]) -> None:
    """No ``x._name`` (x not ``self``) where ``_name`` is private to an rclpy node,
    entity or executor."""
    hits = {str(path.relative_to(PACKAGE.parent)): sorted(found) for path, text in sources()
            if (found := set(ATTRIBUTE.findall(text)) & private)}
    assert not hits, f"private rclpy attributes used: {hits}"


def test_our_nodes_neither_use_nor_shadow_rclpy_node_internals(node_private: set[str]) -> None:
    """In a module defining a Node subclass, ``self._name`` is the node's own attribute
    only if rclpy's Node has no such private attribute."""
    hits = {str(path.relative_to(PACKAGE.parent)): sorted(found) for path, text in sources()
            if re.search(r"^class \w+\((\w+\.)?Node\)", text, re.M)
            and (found := set(OWN.findall(text)) & node_private)}
    assert not hits, f"rclpy Node internals used or shadowed: {hits}"
