"""The address space: ``Objects/Roadheaders/<name>`` per machine, with engineering units.

Every node of a machine has a string node id in the namespace ``urn:roadheader-planner``,
``<name>.<path>`` (``rh1.MeasuredPose.X_m``, ``rh1.Command.LeftWheel_rpm``,
``rh1.StartCorrection``), so a control system can address it without browsing. Every numeric
variable carries the ``EngineeringUnits`` property (an ``EUInformation`` with the UNECE code of
its unit, OPC UA Part 8 5.6.3).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from asyncua import ua
from asyncua.common.node import Node
from asyncua.server.server import Server
from asyncua.ua.object_ids import ObjectIds
from asyncua.ua.uatypes import Int16, Int32, String, UInt32

NAMESPACE = "urn:roadheader-planner"
UNECE_NAMESPACE = "http://www.opcfoundation.org/UA/units/un/cefact"
IDLE = "idle"
"""``Status`` of a machine that has never had a session."""


@dataclass(frozen=True)
class Unit:
    """An engineering unit: its UNECE common code and how it is shown."""

    code: str
    """UNECE Recommendation 20 common code, e.g. ``MTR``."""
    display: str
    description: str


METRE = Unit("MTR", "m", "metre")
DEGREE = Unit("DD", "deg", "degree (angle), counter-clockwise from +x (east)")
RPM = Unit("RPM", "r/min", "revolutions per minute")
METRE_PER_STEP = Unit("MTR", "m/step", "metre per control step")
DEGREE_PER_STEP = Unit("DD", "deg/step", "degree per control step")
ONE = Unit("C62", "1", "one (a count)")


def node_id(text: str, idx: int) -> ua.NodeId:
    """The string node id ``text`` in namespace ``idx``."""
    return ua.NodeId(String(text), Int16(idx))


def numeric_id(number: int) -> ua.NodeId:
    """A node id of namespace 0 (``ua.ObjectIds``)."""
    return ua.NodeId(Int32(number))


def status(code: int) -> ua.StatusCode:
    """The status code of a ``ua.StatusCodes`` value."""
    return ua.StatusCode(UInt32(code))


def unece_unit_id(code: str) -> int:
    """The ``UnitId`` of a UNECE common code (OPC UA Part 8: the characters' bytes, big end
    first).

    >>> unece_unit_id("MTR")
    5067858
    >>> unece_unit_id("C62")
    4404786
    """
    unit_id = 0
    for char in code:
        unit_id = (unit_id << 8) | ord(char)
    return unit_id


def eu_information(unit: Unit) -> ua.EUInformation:
    return ua.EUInformation(
        NamespaceUri=UNECE_NAMESPACE,
        UnitId=unece_unit_id(unit.code),
        DisplayName=ua.LocalizedText(unit.display),
        Description=ua.LocalizedText(unit.description),
    )


POSE_FIELDS: tuple[tuple[str, Unit], ...] = (
    ("X_m", METRE),
    ("Y_m", METRE),
    ("Heading_deg", DEGREE),
)
COMMAND_FIELDS: tuple[tuple[str, Unit], ...] = (
    ("LeftWheel_rpm", RPM),
    ("RightWheel_rpm", RPM),
    ("V_m_per_step", METRE_PER_STEP),
    ("Turn_deg_per_step", DEGREE_PER_STEP),
)
Method = Callable[..., Awaitable[Any]]
"""A method callback: the parent node id, then the input variants; a list of variants or a bad
``ua.StatusCode`` back."""


@dataclass(frozen=True)
class MachineNodes:
    """The nodes of one machine."""

    name: str
    pose: dict[str, Node]
    """``X_m``, ``Y_m``, ``Heading_deg``, ``Sequence`` of ``MeasuredPose`` (written by clients)."""
    command: dict[str, Node]
    """``LeftWheel_rpm``, ``RightWheel_rpm``, ``V_m_per_step``, ``Turn_deg_per_step``,
    ``Sequence`` of ``Command`` (read-only)."""
    status: Node
    last_fault: Node
    session_id: Node


def _argument(name: str, variant: ua.VariantType, description: str) -> ua.Argument:
    return ua.Argument(
        Name=name,
        DataType=numeric_id(variant.value),
        ValueRank=-1,
        ArrayDimensions=[],
        Description=ua.LocalizedText(description),
    )


POSE_ARGUMENTS = [
    _argument("X_m", ua.VariantType.Double, "x of the pose, mine frame [m]"),
    _argument("Y_m", ua.VariantType.Double, "y of the pose, mine frame [m]"),
    _argument("Heading_deg", ua.VariantType.Double, "heading from +x, counter-clockwise [deg]"),
]


async def _numeric(
    parent: Node, idx: int, path: str, name: str, unit: Unit, variant: ua.VariantType
) -> Node:
    initial = 0.0 if variant == ua.VariantType.Double else 0
    node = await parent.add_variable(
        node_id(path, idx), ua.QualifiedName(name, idx), ua.Variant(initial, variant)
    )
    await node.add_property(
        node_id(f"{path}.EngineeringUnits", idx),
        ua.QualifiedName("EngineeringUnits", 0),
        ua.Variant(eu_information(unit), ua.VariantType.ExtensionObject),
        datatype=numeric_id(ObjectIds.EUInformation),
    )
    return node


async def _group(
    parent: Node, idx: int, prefix: str, fields: tuple[tuple[str, Unit], ...]
) -> dict[str, Node]:
    nodes = {
        name: await _numeric(parent, idx, f"{prefix}.{name}", name, unit, ua.VariantType.Double)
        for name, unit in fields
    }
    nodes["Sequence"] = await _numeric(
        parent, idx, f"{prefix}.Sequence", "Sequence", ONE, ua.VariantType.UInt32
    )
    return nodes


async def add_machine(
    server: Server,
    idx: int,
    roadheaders: Node,
    name: str,
    start_correction: Method,
    relocalise: Method,
    cancel: Method,
) -> MachineNodes:
    """Add ``Roadheaders/<name>`` with its variables and methods."""
    machine = await roadheaders.add_object(node_id(name, idx), ua.QualifiedName(name, idx))
    pose_object = await machine.add_object(
        node_id(f"{name}.MeasuredPose", idx), ua.QualifiedName("MeasuredPose", idx)
    )
    pose = await _group(pose_object, idx, f"{name}.MeasuredPose", POSE_FIELDS)
    for node in pose.values():
        await node.set_writable()
    command_object = await machine.add_object(
        node_id(f"{name}.Command", idx), ua.QualifiedName("Command", idx)
    )
    command = await _group(command_object, idx, f"{name}.Command", COMMAND_FIELDS)

    async def text(leaf: str, value: str) -> Node:
        return await machine.add_variable(
            node_id(f"{name}.{leaf}", idx),
            ua.QualifiedName(leaf, idx),
            ua.Variant(value, ua.VariantType.String),
        )

    status = await text("Status", IDLE)
    last_fault = await text("LastFault", "")
    session_id = await text("SessionId", "")
    session_out = _argument("SessionId", ua.VariantType.String, "the new session's id")
    sequence_in = _argument("Sequence", ua.VariantType.UInt32, "the session's next sequence")
    await machine.add_method(
        node_id(f"{name}.StartCorrection", idx),
        ua.QualifiedName("StartCorrection", idx),
        start_correction,
        POSE_ARGUMENTS,
        [session_out],
    )
    await machine.add_method(
        node_id(f"{name}.Relocalise", idx),
        ua.QualifiedName("Relocalise", idx),
        relocalise,
        [sequence_in, *POSE_ARGUMENTS],
        [],
    )
    await machine.add_method(
        node_id(f"{name}.Cancel", idx), ua.QualifiedName("Cancel", idx), cancel, [], []
    )
    return MachineNodes(name, pose, command, status, last_fault, session_id)


async def add_roadheaders(server: Server) -> tuple[int, Node]:
    """Register the namespace and add ``Objects/Roadheaders``: ``(namespace index, folder)``."""
    idx = await server.register_namespace(NAMESPACE)
    folder = await server.nodes.objects.add_folder(
        node_id("Roadheaders", idx), ua.QualifiedName("Roadheaders", idx)
    )
    return idx, folder
