"""Message definitions and rosbags typestores for the log readers and writers.

``control_msgs/JointTrajectoryControllerState`` is not in rosbags' built-in typestores; its
``.msg`` text is registered here in every layout iacli reads:

- ``ros1``: ROS 1 (and ROS 2 Foxy/Galactic) ``desired/actual/error`` (md5 10817c60...).
- ``humble_4_0``: Humble 4.0-4.3, the ROS 1 layout plus multi-DOF ``desired/actual/error``.
- ``humble``: Humble 4.4+ (what ``ros2_controllers`` Humble publishes on ``~/controller_state``
  and ``~/state``): ``reference/feedback/error/output``, the deprecated ``desired/actual``,
  and the multi-DOF counterparts.
- ``iron``: Iron (control_msgs 5.0-5.2): ``reference/feedback/error/output`` only.
- ``jazzy``: Jazzy+ (5.3+): Iron plus ``speed_scaling_factor``.

Logs written by iacli use ``ros1`` for ROS 1 bags and ``humble`` for ROS 2 formats. Bags
without type definitions (Foxy/Humble ``.db3``) are decoded by trying the ROS 2 layouts in
the order of :data:`ROS2_LAYOUT_ORDER` (a wrong layout fails the CDR size check).
"""

from __future__ import annotations

from functools import cache, lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

JOINT_STATE = "sensor_msgs/msg/JointState"
CONTROLLER_STATE = "control_msgs/msg/JointTrajectoryControllerState"
STRING = "std_msgs/msg/String"

#: md5 of sensor_msgs/JointState in ROS 1 (the fast decoder's layout).
JOINT_STATE_MD5 = "3066dcd76a6cfaef579bd0f34173e9fd"
#: md5 of control_msgs/JointTrajectoryControllerState in ROS 1.
CONTROLLER_STATE_MD5 = "10817c60c2486ef6b33e97dcd87f4474"

_POINT = "trajectory_msgs/JointTrajectoryPoint"
_MULTI = "trajectory_msgs/MultiDOFJointTrajectoryPoint"

CONTROLLER_MSG: dict[str, str] = {
    "ros1": f"""Header header
string[] joint_names
{_POINT} desired
{_POINT} actual
{_POINT} error  # Redundant, but useful
""",
    "humble_4_0": f"""std_msgs/Header header
string[] joint_names
{_POINT} desired
{_POINT} actual
{_POINT} error  # Redundant, but useful

string[] multi_dof_joint_names
{_MULTI} multi_dof_desired
{_MULTI} multi_dof_actual
{_MULTI} multi_dof_error  # Redundant, but useful
""",
    "humble": f"""# This message presents current controller state of JTC

# Header timestamp should be update time of controller state
std_msgs/Header header

string[] joint_names
# The set point, that is, desired state.
{_POINT} reference
# Current value of the process (ie: latest sensor measurement on the controlled value).
{_POINT} feedback
# The error of the controlled value, essentially reference - feedback.
{_POINT} error
# Current output of the controller.
{_POINT} output
# -- deprecated --
{_POINT} desired
{_POINT} actual

string[] multi_dof_joint_names
{_MULTI} multi_dof_reference
{_MULTI} multi_dof_feedback
{_MULTI} multi_dof_error
{_MULTI} multi_dof_output
# -- deprecated --
{_MULTI} multi_dof_desired
{_MULTI} multi_dof_actual
""",
    "iron": f"""std_msgs/Header header
string[] joint_names
{_POINT} reference
{_POINT} feedback
{_POINT} error
{_POINT} output
string[] multi_dof_joint_names
{_MULTI} multi_dof_reference
{_MULTI} multi_dof_feedback
{_MULTI} multi_dof_error
{_MULTI} multi_dof_output
""",
}
CONTROLLER_MSG["jazzy"] = CONTROLLER_MSG["iron"] + "float64 speed_scaling_factor\n"

#: Trial order for ROS 2 bags that carry no type definitions.
ROS2_LAYOUT_ORDER: tuple[str, ...] = ("humble", "humble_4_0", "ros1", "iron", "jazzy")


@cache
def ros1_typestore() -> Typestore:
    """ROS1_NOETIC plus control_msgs/JointTrajectoryControllerState (ROS 1 layout)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(CONTROLLER_MSG["ros1"], CONTROLLER_STATE))
    return store


@cache
def ros2_typestore(layout: str = "humble") -> Typestore:
    """ROS2_HUMBLE plus control_msgs/JointTrajectoryControllerState in ``layout``."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(CONTROLLER_MSG[layout], CONTROLLER_STATE))
    return store


@lru_cache(maxsize=64)
def typestore_from_definition(msgtype: str, text: str, fmt: str) -> Typestore:
    """A typestore holding ``msgtype`` parsed from a bag's own definition text.

    ``fmt``: ``"msg"`` (ROS 1 / ros2msg, dependencies after ``====`` separators) or
    ``"idl"``. Raises rosbags' ``TypesysError`` (callers wrap it).
    """
    from rosbags.typesys import get_types_from_idl

    store = get_typestore(Stores.EMPTY)
    if fmt == "idl":
        sep = "=" * 80 + "\n"
        if text.startswith(f"{sep}IDL: "):
            for part in text.split(sep)[1:]:
                store.register(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            store.register(get_types_from_idl(text))
    else:
        store.register(get_types_from_msg(text, msgtype))
    return store


def normalize_type(msgtype: str) -> str:
    """``sensor_msgs/JointState`` and ``sensor_msgs/msg/JointState`` -> the latter."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype.strip()
