"""Conversion between SwarmCarry's domain types and standard common_interfaces messages.

This is the one place that maps the domain to messages. Every ``*_from_msg`` validates what
arrives (non-finite numbers, wrong sizes, a covariance that is not symmetric positive
semi-definite, an unknown agent id, a wrong frame) and raises
:class:`~swarm_msgs_py.types.ContractError` naming the message field and the reason.

| domain type | message | encoding |
| --- | --- | --- |
| AgentEstimate | nav_msgs/Odometry | header.frame_id ``world``, child_frame_id ``agent_<i>``, |
| | | pose.position (x, y, 0); pose.covariance rows/cols 0-1 = P_i, the rest 0 |
| PlanarStep | geometry_msgs/Vector3Stamped | frame ``world``, vector (dx, dy, r): r = 1 |
| | | when the agent lets go of its rod before the step (``release``), else 0 |
| Bearings | sensor_msgs/JointState | frame ``world``, name ``agent_<j>``, position z_ij [rad] |
| PositionFix | geometry_msgs/PointStamped | frame ``world``, point (x, y, 0) |
| Waypoints | std_msgs/Float64MultiArray | dims (``waypoint``, W), (``c``, 5N): rows = Eq. 5 |
| LoadPose | geometry_msgs/PoseStamped | frame ``world``, p and the quaternion of R |
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .geometry import matrix_from_quaternion, quaternion_from_matrix
from .topics import AGENT_PREFIX, agent_frame
from .types import (AgentEstimate, Bearings, check_agent_id, check_covariance, ContractError,
                    finite_array, LoadPose, PlanarStep, PositionFix, WORLD_FRAME, Waypoints)

_NS = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    if stamp.sec < 0:
        raise ContractError('header.stamp', f'negative time ({stamp.sec} s)')
    return stamp.sec * _NS + stamp.nanosec


def ns_to_stamp(ns: int) -> Time:
    """Return integer nanoseconds as a builtin_interfaces/Time (int32 seconds)."""
    sec, nanosec = divmod(int(ns), _NS)
    if not 0 <= sec < 2**31:
        raise ContractError('stamp_ns', f'{ns} ns does not fit builtin_interfaces/Time')
    return Time(sec=sec, nanosec=nanosec)


def _check_frame(frame_id: str, field_name: str = 'header.frame_id') -> None:
    if frame_id != WORLD_FRAME:
        raise ContractError(field_name, f'expected frame {WORLD_FRAME!r}, got {frame_id!r}')


def _agent_from_frame(frame: str, n_agents: int | None, field_name: str) -> int:
    digits = frame[len(AGENT_PREFIX):]
    if not frame.startswith(AGENT_PREFIX) or not digits.isdigit():
        raise ContractError(field_name, f'expected {AGENT_PREFIX}<id>, got {frame!r}')
    return check_agent_id(int(digits), n_agents, field_name)


# --- AgentEstimate <-> nav_msgs/Odometry -----------------------------------------------------

def estimate_to_msg(estimate: AgentEstimate) -> Odometry:
    """Encode agent i's shared estimate (x~_i, P_i) as nav_msgs/Odometry."""
    msg = Odometry()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = ns_to_stamp(estimate.stamp_ns)
    msg.child_frame_id = agent_frame(estimate.agent_id)
    msg.pose.pose.position.x = float(estimate.position[0])
    msg.pose.pose.position.y = float(estimate.position[1])
    msg.pose.pose.orientation.w = 1.0
    cov = np.zeros((6, 6))
    cov[:2, :2] = estimate.covariance
    msg.pose.covariance = cov.ravel().tolist()
    return msg


def estimate_from_msg(msg: Odometry, n_agents: int | None = None) -> AgentEstimate:
    """Decode and validate a shared estimate; ``n_agents`` bounds the agent id."""
    _check_frame(msg.header.frame_id)
    agent_id = _agent_from_frame(msg.child_frame_id, n_agents, 'child_frame_id')
    p = msg.pose.pose.position
    position = finite_array([p.x, p.y], 'pose.pose.position', (2,))
    if not math.isfinite(p.z) or p.z != 0.0:
        raise ContractError('pose.pose.position.z', f'agents are on the floor, got z={p.z}')
    cov = finite_array(np.asarray(msg.pose.covariance), 'pose.covariance', (36,)).reshape(6, 6)
    P = np.array(cov[:2, :2])
    check_covariance(P, 'pose.covariance')
    return AgentEstimate(agent_id, position, P, stamp_to_ns(msg.header.stamp))


# --- PlanarStep <-> geometry_msgs/Vector3Stamped ---------------------------------------------

#: ``vector.z`` of a commanded step that lets go of the rod first (:attr:`PlanarStep.release`).
RELEASE_FLAG = 1.0


def step_to_msg(step: PlanarStep) -> Vector3Stamped:
    """Encode an odometry step d_i(k) or a commanded step; the agent is the topic's.

    The step is planar, so ``vector.z`` carries the release flag: :data:`RELEASE_FLAG` when
    the agent lets go of its rod before stepping, else 0.
    """
    msg = Vector3Stamped()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = ns_to_stamp(step.stamp_ns)
    msg.vector.x = float(step.delta[0])
    msg.vector.y = float(step.delta[1])
    msg.vector.z = RELEASE_FLAG if step.release else 0.0
    return msg


def step_from_msg(msg: Vector3Stamped, agent_id: int, allow_release: bool = True
                  ) -> PlanarStep:
    """Decode and validate agent ``agent_id``'s step (the id comes from the topic).

    ``vector.z`` must be 0 or, for a command (``allow_release``), :data:`RELEASE_FLAG`; an
    odometry step (``allow_release`` False) never lets go of anything.
    """
    _check_frame(msg.header.frame_id)
    v = msg.vector
    delta = finite_array([v.x, v.y], 'vector', (2,))
    if not (v.z == 0.0 or (allow_release and v.z == RELEASE_FLAG)):
        allowed = f'0 or {RELEASE_FLAG:g} (release)' if allow_release else '0'
        raise ContractError('vector.z', f'a planar step has z = {allowed}, got {v.z}')
    return PlanarStep(agent_id, delta, stamp_to_ns(msg.header.stamp),
                      release=v.z == RELEASE_FLAG)


# --- PositionFix <-> geometry_msgs/PointStamped -----------------------------------------------

def fix_to_msg(fix: PositionFix) -> PointStamped:
    """Encode the anchor's position fix; the agent is the topic's."""
    msg = PointStamped()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = ns_to_stamp(fix.stamp_ns)
    msg.point.x, msg.point.y = float(fix.position[0]), float(fix.position[1])
    return msg


def fix_from_msg(msg: PointStamped, agent_id: int) -> PositionFix:
    """Decode and validate agent ``agent_id``'s position fix (planar: ``point.z`` is 0)."""
    _check_frame(msg.header.frame_id)
    p = msg.point
    position = finite_array([p.x, p.y], 'point', (2,))
    if p.z != 0.0:
        raise ContractError('point.z', f'a planar fix has z = 0, got {p.z}')
    return PositionFix(agent_id, position, stamp_to_ns(msg.header.stamp))


# --- Bearings <-> sensor_msgs/JointState -----------------------------------------------------

def bearings_to_msg(bearings: Bearings) -> JointState:
    """Encode Z_i(k): one named entry ``agent_<j>`` per peer, the angle z_ij in ``position``."""
    msg = JointState()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = ns_to_stamp(bearings.stamp_ns)
    msg.name = [agent_frame(int(j)) for j in bearings.peer_ids]
    msg.position = bearings.angles.tolist()
    return msg


def bearings_from_msg(msg: JointState, agent_id: int, n_agents: int | None = None) -> Bearings:
    """Decode and validate agent ``agent_id``'s bearings (the id comes from the topic)."""
    _check_frame(msg.header.frame_id)
    if len(msg.name) != len(msg.position):
        raise ContractError('position', f'{len(msg.position)} angles for {len(msg.name)} '
                            'names')
    if len(msg.velocity) or len(msg.effort):
        raise ContractError('velocity', 'bearings carry angles only (velocity and effort '
                            'must be empty)')
    ids = [_agent_from_frame(name, n_agents, f'name[{k}]') for k, name in enumerate(msg.name)]
    return Bearings(agent_id, np.array(ids, dtype=np.int64),
                    np.asarray(msg.position, dtype=float), stamp_to_ns(msg.header.stamp))


# --- Waypoints <-> std_msgs/Float64MultiArray ------------------------------------------------

def waypoints_to_msg(waypoints: Waypoints) -> Float64MultiArray:
    """Encode the plan as a (W, 5N) row-major matrix of configuration vectors (Eq. 5)."""
    rows = waypoints.as_matrix()
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label='waypoint', size=rows.shape[0], stride=rows.size),
        MultiArrayDimension(label='c', size=rows.shape[1], stride=rows.shape[1]),
    ]
    msg.data = rows.ravel().tolist()
    return msg


def waypoints_from_msg(msg: Float64MultiArray, n_agents: int | None = None) -> Waypoints:
    """Decode and validate a plan; ``n_agents`` is the swarm size it must have."""
    dims = msg.layout.dim
    if len(dims) != 2 or [d.label for d in dims] != ['waypoint', 'c']:
        raise ContractError('layout.dim', "expected two dimensions labelled 'waypoint', 'c'")
    w, width = dims[0].size, dims[1].size
    if msg.layout.data_offset != 0 or len(msg.data) != w * width:
        raise ContractError('data', f'expected {w} x {width} values, got {len(msg.data)} '
                            f'(offset {msg.layout.data_offset})')
    if width == 0 or width % 5:
        raise ContractError('layout.dim[1].size', f'a configuration has 5N values, got {width}')
    if n_agents is not None and width != 5 * n_agents:
        raise ContractError('layout.dim[1].size', f'expected 5N = {5 * n_agents} for '
                            f'{n_agents} agents, got {width}')
    rows = finite_array(np.asarray(msg.data), 'data', (w * width,)).reshape(w, width)
    return Waypoints.from_matrix(rows)


# --- LoadPose <-> geometry_msgs/PoseStamped --------------------------------------------------

def load_pose_to_msg(pose: LoadPose, stamp_ns: int = 0) -> PoseStamped:
    """Encode the load's pose (p, R) with R as a unit quaternion."""
    msg = PoseStamped()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, pose.position)
    q = quaternion_from_matrix(pose.rotation)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = map(float, q)
    return msg


def load_pose_from_msg(msg: PoseStamped) -> tuple[int, LoadPose]:
    """Decode and validate the load's pose; returns (stamp [ns], pose)."""
    _check_frame(msg.header.frame_id)
    p, o = msg.pose.position, msg.pose.orientation
    position = finite_array([p.x, p.y, p.z], 'pose.position', (3,))
    q = finite_array([o.x, o.y, o.z, o.w], 'pose.orientation', (4,))
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-6:
        raise ContractError('pose.orientation', f'not a unit quaternion (norm {norm:.6g})')
    return stamp_to_ns(msg.header.stamp), LoadPose(position, matrix_from_quaternion(q))
