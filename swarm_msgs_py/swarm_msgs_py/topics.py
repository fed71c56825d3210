"""Every topic of the SwarmCarry graph, its message type and its QoS, in one place.

| topic | type | QoS | from -> to |
| --- | --- | --- | --- |
| ``/clock`` | rosgraph_msgs/Clock | CLOCK | sim -> all |
| ``/agent_<i>/estimate`` | nav_msgs/Odometry | ESTIMATE | agent i -> other agents |
| ``/agent_<i>/odom_step`` | geometry_msgs/Vector3Stamped | MEASUREMENT | sim -> agent i |
| ``/agent_<i>/bearings`` | sensor_msgs/JointState | MEASUREMENT | sim -> agent i |
| ``/agent_<a>/fix`` | geometry_msgs/PointStamped | MEASUREMENT | sim -> the anchor agent a |
| ``/agent_<i>/turn`` | std_msgs/UInt64 | COMMAND | sim -> agent i (its turn at step t_k) |
| ``/agent_<i>/cmd_step`` | geometry_msgs/Vector3Stamped | COMMAND | agent i -> sim |
| ``/planner/waypoints`` | std_msgs/Float64MultiArray | LATCHED | planner -> agents |
| ``/planner/replan_request`` | std_msgs/Float64MultiArray | REPLAN_REQUEST | agents -> planner |
| ``/planner/replan`` | std_msgs/Float64MultiArray | LATCHED | planner -> agents |
| ``/planner/replan_failed`` | std_msgs/Float64MultiArray | LATCHED | planner -> sim |
| ``/truth/load`` | geometry_msgs/PoseStamped | TRUTH | sim -> recording only |
| ``/truth/agents`` | geometry_msgs/PoseArray | TRUTH | sim -> recording only |

Agents live in the namespace ``agent_<i>``; between agents travels ONLY the estimate (Sec.
II-B). Where the scenario has a position fix (``noise.sigma_fix``: Sec. II-A's known position
of one robot), the anchor agent gets one each time-step with its odometry step. After agents
died (issue 7), the others ask the planner for a plan without them and get it on
``/planner/replan`` (the encodings are :mod:`swarm_planner.degraded`'s). The sim listens to
both, holding its clock while the swarm waits for the re-plan, and ends the run when the
planner says on ``/planner/replan_failed`` that no plan will come. The truth topics are for
evaluation and recording; no agent subscribes to them.
"""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from .types import check_agent_id

CLOCK = '/clock'
WAYPOINTS = '/planner/waypoints'
TRUTH_LOAD = '/truth/load'
TRUTH_AGENTS = '/truth/agents'
#: An agent's request for a plan without the agents that died (issue 7).
REPLAN_REQUEST = '/planner/replan_request'
#: The planner's plan for the agents left (latched, like the way-points).
REPLAN = '/planner/replan'
#: The planner's word that a set of dead agents gets no plan: every request failed (latched).
REPLAN_FAILED = '/planner/replan_failed'

#: Prefix of an agent's namespace: agent i lives in ``/agent_<i>``.
AGENT_PREFIX = 'agent_'


def agent_namespace(agent_id: int) -> str:
    """Return ``/agent_<i>``, the namespace of agent i."""
    return f'/{AGENT_PREFIX}{check_agent_id(agent_id, None)}'


def agent_frame(agent_id: int) -> str:
    """Return ``agent_<i>``, agent i's frame id (the estimate's child frame)."""
    return f'{AGENT_PREFIX}{check_agent_id(agent_id, None)}'


def estimate_topic(agent_id: int) -> str:
    """Return agent i's shared estimate topic (nav_msgs/Odometry)."""
    return f'{agent_namespace(agent_id)}/estimate'


def odom_step_topic(agent_id: int) -> str:
    """Return agent i's odometry-step topic, d_i(k) of Eq. 1 (geometry_msgs/Vector3Stamped)."""
    return f'{agent_namespace(agent_id)}/odom_step'


def bearings_topic(agent_id: int) -> str:
    """Return agent i's bearings topic, Z_i(k) of Eq. 2-3 (sensor_msgs/JointState)."""
    return f'{agent_namespace(agent_id)}/bearings'


def fix_topic(agent_id: int) -> str:
    """Return the anchor agent's position-fix topic (geometry_msgs/PointStamped)."""
    return f'{agent_namespace(agent_id)}/fix'


def turn_topic(agent_id: int) -> str:
    """Return agent i's turn topic: std_msgs/UInt64 carrying t_k [ns], the step's stamp."""
    return f'{agent_namespace(agent_id)}/turn'


def command_topic(agent_id: int) -> str:
    """Return agent i's commanded-step topic (geometry_msgs/Vector3Stamped)."""
    return f'{agent_namespace(agent_id)}/cmd_step'


#: The sim's clock, as rclpy's TimeSource subscribes to it.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Shared estimates. Reliable although they are sensor-like: the swarm's lockstep waits for
#: every live peer's estimate of each time-step (:mod:`swarm_agent.sync`), so a lost one would
#: cost a liveness deadline instead of a step; deep enough for a replay's bursts.
ESTIMATE_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE)
#: The sim's measurements to one agent: the filter needs every one, in order.
MEASUREMENT_QOS = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE)
#: An agent's commanded step: reliable, a lost command would stall the turn.
COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
#: What the agents publish in the lockstep (their estimates, their commands), durable: the
#: writer keeps its last messages for a reader that it matches late. Discovery is not
#: symmetric in time (a reader may know the writer before the writer knows the reader), so
#: the first estimate or command could otherwise miss a peer or the sim, and the lockstep
#: would wait for it (issue 7). Compatible with volatile readers of ESTIMATE_QOS/COMMAND_QOS.
ESTIMATE_DURABLE_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_DURABLE_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: A re-plan request: reliable, every agent of the swarm may send one at the same time.
REPLAN_REQUEST_QOS = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST,
                                reliability=ReliabilityPolicy.RELIABLE)
#: The plan and the world: reliable and transient local, so a late joiner gets them.
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Ground truth for recording and evaluation.
TRUTH_QOS = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)

#: Event callbacks of the lockstep's publishers and subscriptions (sim and agents): none.
#: rclpy's default gives every publisher and subscription two event handlers (incompatible
#: QoS, incompatible type), each a waitable that the single-threaded executor adds to its wait
#: set at every wake-up: 62 in the sim of six agents, 26 in an agent. Without them a fig5 run
#: of 200 steps took about a quarter less CPU over all its processes (docs/RESULTS.md, "Speed:
#: live against in-process"). The QoS of these entities is this module's contract; a
#: foreign node whose QoS does not match is still warned by its own default handlers.
LOCKSTEP_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
LOCKSTEP_SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
